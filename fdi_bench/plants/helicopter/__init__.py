"""The Quanser 3-DoF helicopter of Perez-Ventura et al. (2020), the built-in default plant.

``spec`` (its signals), ``model`` (Table 2, (1a)-(1c), (6)-(12)), ``gains`` and
``controllers`` (CTA (10)-(15)), ``closed_loop`` (the simulated loop's kernels), ``plant``
(:data:`~fdi_bench.plants.helicopter.plant.PLANT`, the object that ties them together),
and ``report`` (the paper's tables and findings, for the report).
"""
