"""Child processes run fdi-bench code only: the user's script is never run again in them."""

import subprocess
import sys

SCRIPT = """
from fdi_bench import load_suite, run_suite
print("body")
res = run_suite(load_suite({suite!r}), detectors=["diff-residual"], progress=False)
print(sorted({{(r["detector"], r["status"]) for r in res.runs}}))
"""

SCEN = """
duration = 12.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 9.0
"""

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 5.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""


def test_a_script_without_main_guard_or_from_stdin_runs_once(tmp_path):
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    code = SCRIPT.format(suite=str(tmp_path / "suite.toml"))
    (tmp_path / "script.py").write_text(code)
    expected = "[('diff-residual', 'ok'), ('no-alarm', 'ok'), ('oracle', 'ok')]"
    for cmd, stdin in (
        ([sys.executable, str(tmp_path / "script.py")], None),
        ([sys.executable, "-"], code),
    ):
        out = subprocess.run(cmd, input=stdin, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.splitlines() == ["body", expected], (cmd, out.stdout)
        assert "Traceback" not in out.stderr
