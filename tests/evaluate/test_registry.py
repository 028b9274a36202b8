import sys
import textwrap

import numpy as np
import pytest

from fdi_bench.detect.registry import DetectorSpecError, PluginLoadError
from fdi_bench.evaluate.checks import run_checks
from fdi_bench.evaluate.evaluator import NotCalibratedError
from fdi_bench.evaluate.registry import get_evaluator, list_evaluators

BUILTIN = [e.name for e in list_evaluators() if e.origin.startswith("builtin")]


def test_builtins_are_found_by_scanning_the_evaluators_folder():
    assert {"threshold", "far", "cusum", "glr"} <= set(BUILTIN)


@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_evaluator_passes_the_conformance_checks(name):
    failed = [(r.name, r.message) for r in run_checks(get_evaluator(name)) if r.failed]
    assert not failed


def test_display_names_show_the_non_default_parameters():
    assert get_evaluator("cusum[k=0.25]").display_name == "cusum[k=0.25]"
    assert get_evaluator("cusum", k=0.5).display_name == "cusum"


def test_unknown_names_and_parameters_are_refused_with_the_choices():
    with pytest.raises(DetectorSpecError, match="unknown evaluator 'cusm'.*did you mean 'cusum'"):
        get_evaluator("cusm")
    with pytest.raises(DetectorSpecError, match="unknown parameter.*allowed: k, per_hour, h"):
        get_evaluator("cusum[drift=1]")


def test_use_before_calibration_raises():
    with pytest.raises(NotCalibratedError):
        get_evaluator("cusum").run(np.zeros((3, 2)))


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    (tmp_path / "evalplug.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from fdi_bench.evaluate.evaluator import Evaluator

            class Never(Evaluator):
                name = "never"
                def __init__(self, *, level=1.0):
                    self.level = level
                def _calibrate(self, records, dt):
                    return [self.level, self.level]
                def _reset(self):
                    self._state = np.zeros(2)
                def _update(self, row):
                    self._state = np.abs(row)
                    return np.zeros(2, dtype=bool)
                def last_statistic(self):
                    return self._state.copy()

            class NotOne:
                pass
            """
        )
    )
    (tmp_path / "evalbroken.py").write_text("raise SystemExit(3)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for m in ("evalplug", "evalbroken"):
        sys.modules.pop(m, None)


def test_a_plugin_named_by_module_and_class_passes_the_checks(plugin_dir):
    ev = get_evaluator("evalplug:Never[level=2.0]")
    assert not [r for r in run_checks(ev) if r.failed]


def test_broken_plugins_are_refused_with_the_reason(plugin_dir):
    with pytest.raises(PluginLoadError, match=r"sys.exit\(3\)"):
        get_evaluator("evalbroken:Anything")
    with pytest.raises(PluginLoadError, match="not a subclass of .*Evaluator"):
        get_evaluator("evalplug:NotOne")
