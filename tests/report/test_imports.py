"""Output does not depend on orchestration: the report loads without numba or the harness."""

import subprocess
import sys


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_importing_the_report_loads_neither_numba_nor_the_harness_nor_the_simulator():
    mods = _loaded_after("import fdi_bench.report")
    assert "numba" not in mods
    assert not {"fdi_bench.bench.harness", "fdi_bench.sim.simulation"} & mods


def test_importing_the_package_loads_the_public_api_lazily():
    mods = _loaded_after("import fdi_bench")
    assert "numba" not in mods and "pandas" not in mods
    mods = _loaded_after("import fdi_bench; fdi_bench.simulate")
    assert "fdi_bench.sim.simulation" in mods
