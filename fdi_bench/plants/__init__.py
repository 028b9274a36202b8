"""The built-in plants, one folder each.

A plant's folder holds all that is its own: its signal spec, parameters, dynamics,
closed-loop kernel, controllers and the paper-specific parts of its report. The rest of
fdi-bench knows a plant only as a :class:`fdi_bench.sim.plant.Plant`, looked up by the
``kind`` a scenario's ``[plant]`` table names (:func:`fdi_bench.sim.plant.get_plant`).
"""
