"""skyrelay ``envs``: the world the relay UAVs live in.

Geodesy (:mod:`envs.terrain.geodesy`), elevation data (:mod:`envs.terrain.dem`), the local terrain grid
(:mod:`envs.terrain.grid`), the triangulated terrain for the MILP (:mod:`envs.terrain.tin`), radio propagation
(:mod:`envs.radio`), scenarios, the PettingZoo environment (:mod:`envs.relay_env`), the per-step
rules it shares with the evaluator (:mod:`envs.mission.rules`) and the evaluator (:mod:`envs.mission.evaluate`).

Frame convention used throughout the project: a local frame about an :class:`envs.terrain.geodesy.Origin`,
``x`` east and ``y`` north in metres (the ENU east/north of the point's footprint), and ``z`` the
altitude in metres above the vertical datum of the DEM (the EGM96 geoid for SRTM), not the strict
ENU "up" coordinate. See :mod:`envs.terrain.geodesy` for why.

Nothing in ``envs`` imports ``baselines`` or ``agents``.
"""
