"""Layer 1 of ``envs``: geodesy (:mod:`.geodesy`), elevation data (:mod:`.dem`), the local ENU
terrain grid (:mod:`.grid`) and the triangulated terrain of the MILP (:mod:`.tin`)."""
