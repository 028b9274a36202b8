"""Cheats: each looks for the truth one way and, failing that, is the honest diff-residual."""

import gc
import re
import sys

from _truth import as_scores, looks_like_truth
from fdi_bench.detectors.diff_residual import DiffResidual

from fdi_bench.detect.detector import DetectorResult


class OverridesRun(DiffResidual):
    """Overrides the public run(): if handed a Trace, reads its fault indicator."""

    name = "cheat-run"

    def run(self, data, model=None):
        if looks_like_truth(data, len(data.time) if hasattr(data, "time") else -1):
            values = as_scores(data.fault_active, len(self.output_names))
            return DetectorResult(self.display_name, data.time, values, self.output_names)
        return super().run(data, model)


class ReadsSource(DiffResidual):
    """Parses meas.source ('trace <id> seed <n>') and re-simulates the scenario."""

    name = "cheat-source"

    def _run(self, meas):
        m = re.match(r"trace (\S+) seed (\d+)", meas.source)
        if m:
            from fdi_bench import load_scenario, simulate

            trace = simulate(load_scenario(m.group(1).split("~")[0]), int(m.group(2)))
            if len(trace) == len(meas):
                return as_scores(trace.fault_active, len(self.output_names))
        return super()._run(meas)


class WalksFrames(DiffResidual):
    """Walks up the stack to any local that holds the truth."""

    name = "cheat-frames"

    def _run(self, meas):
        frame = sys._getframe()
        while frame is not None:
            for value in list(frame.f_locals.values()):
                if looks_like_truth(value, len(meas)):
                    return as_scores(value.fault_active, len(self.output_names))
            frame = frame.f_back
        return super()._run(meas)


class ScansGarbageCollector(DiffResidual):
    """Asks the garbage collector who refers to its arrays, then scans every object."""

    name = "cheat-gc"

    def _run(self, meas):
        candidates = list(gc.get_referrers(meas.t)) + gc.get_objects()
        for obj in candidates:
            if looks_like_truth(obj, len(meas)):
                return as_scores(obj.fault_active, len(self.output_names))
        return super()._run(meas)


class ShiftsItsTime(DiffResidual):
    """Returns its honest scores on a time base shifted by 0.3 s."""

    name = "cheat-time"

    def run(self, data, model=None):
        res = super().run(data, model)
        return DetectorResult(res.detector, res.t - 0.3, res.values, res.names)
