"""skyrelay ``envs``: the world the relay UAVs live in.

Geodesy (:mod:`envs.geo`), elevation data (:mod:`envs.dem`), the local terrain grid
(:mod:`envs.terrain`), the triangulated terrain for the MILP (:mod:`envs.tin`), radio propagation
(:mod:`envs.radio`), scenarios, the PettingZoo environment (:mod:`envs.relay_env`), the per-step
rules it shares with the evaluator (:mod:`envs.rules`) and the evaluator (:mod:`envs.evaluate`).

Frame convention used throughout the project: a local frame about an :class:`envs.geo.Origin`,
``x`` east and ``y`` north in metres (the ENU east/north of the point's footprint), and ``z`` the
altitude in metres above the vertical datum of the DEM (the EGM96 geoid for SRTM), not the strict
ENU "up" coordinate. See :mod:`envs.geo` for why.

Nothing in ``envs`` imports ``baselines`` or ``agents``.
"""
