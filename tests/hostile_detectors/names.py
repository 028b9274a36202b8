"""Names meant to take a row or break a table: a rival's, a reference's, markup, a newline.

Each scores the angles themselves (cheap, causal, deterministic, and unlike the honest
diff-residual), so that a row merged with the one whose name it copies would show.
"""

import numpy as np

from fdi_bench.detect.detector import Detector


class _Angles(Detector):
    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return 100.0 * np.asarray(y[:2], dtype=float)

    def _run(self, meas):
        return 100.0 * np.array(meas.angles[:, :2], dtype=float)


class TakesARivalsName(_Angles):
    name = "diff-residual"


class TakesTheOraclesName(_Angles):
    name = "oracle"


class MarksUp(_Angles):
    name = "a|b<b>x</b>[l](http://x)"


class SplitsTheRow(_Angles):
    name = "split\n| row"


class ForgesAnEvaluatorRow(_Angles):
    name = "diff-residual + cusum"
