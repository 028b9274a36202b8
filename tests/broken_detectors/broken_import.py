import fdi_bench_this_module_does_not_exist  # noqa: F401

from fdi_bench.detect.detector import Detector


class NeverLoads(Detector):
    name = "never-loads"
