"""The embedded general-scene world (docs/general.md): scene families where the past matters.

:mod:`.scenes` (families, categories, config, ``simulate``), :mod:`.world` (the 10 Hz loop, Scenario ->
Clip), :mod:`.road` (maps), :mod:`.agents` (movers, lights), :mod:`.render` (frames),
:mod:`.visibility` (visible pixel areas with occlusion), :mod:`.groundtruth` (map tests for annotators).
Longitudinal dynamics (state along a path, IDM, line stop, integrator) are :mod:`admemo.sim.dynamics`'s,
shared with the all-way-stop world (:mod:`admemo.sim.world`); nothing here imports that world.
"""
