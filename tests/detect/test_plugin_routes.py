"""One plug-in file, with a cached numba kernel, loads through every route in any order
and after an edit, in one kernel cache: numba names a kernel's cache files by the file, so
the routes (a drop-in module, ``module:Class``) must not serve each other's."""

import os
import subprocess
import sys

import pytest

PLUGIN = """
import numpy as np
from numba import njit

from fdi_bench.detectors.diff_residual import DiffResidual


@njit(cache=True)
def _scaled(a, k):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[i, j] = a[i, j] * k{extra}
    return out


class ESOResidual(DiffResidual):
    name = "eso"

    def _run(self, meas):
        return _scaled(np.ascontiguousarray(super()._run(meas)), 1.0)
"""


def _check(cwd, *route):
    env = {**os.environ, "PYTHONPATH": str(cwd / "plug")}
    cmd = [sys.executable, "-m", "fdi_bench.cli", "check", *route]
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    return out.returncode, out.stdout + out.stderr


@pytest.mark.slow
def test_a_file_loads_as_a_dropin_and_as_module_class_alternately_and_after_an_edit(tmp_path):
    (tmp_path / "plug").mkdir()
    path = tmp_path / "plug" / "eso_residual.py"
    path.write_text(PLUGIN.format(extra=""))
    dropin = ("eso", "--detector-path", str(tmp_path / "plug"))
    module = ("eso_residual:ESOResidual",)
    for route in (dropin, module, dropin):
        code, out = _check(tmp_path, *route)
        assert code == 0 and "12 passed, 0 failed" in out, out[-1500:]
    path.write_text(PLUGIN.format(extra=" + 0.0"))  # an edit: its kernel compiles again
    code, out = _check(tmp_path, *module)
    assert code == 0 and "12 passed, 0 failed" in out, out[-1500:]
