"""Run the OS attacks of ``test_os_sandbox`` in a process of its own and print what they
got, as JSON: for the test that starts the harness as a normal user.

``python os_sandbox_driver.py FOLDER LEVEL...``: one run with the attackers per sandbox
choice, one without them; the last line is ``RESULT {level: {...}}``."""

import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "hostile_detectors"))
sys.path.insert(0, str(HERE))


def main() -> None:
    import test_os_sandbox as t

    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import load_suite

    folder, levels = Path(sys.argv[1]), sys.argv[2:]
    (folder / "back.toml").write_text(t.SCEN)
    (folder / "suite.toml").write_text(t.SUITE.replace("seeds = 2", "seeds = 1"))  # quick
    suite = load_suite(folder / "suite.toml")
    t0 = time.time()
    honest = run_suite(suite, detectors=t.HONEST, jobs=2, progress=False, cache=False)
    print(f"honest run: {time.time() - t0:.1f} s", file=sys.stderr)
    kept = [*t.HONEST, "oracle", "no-alarm"]
    out = {}
    for level in levels:
        specs = [*t.HONEST, *t.FAIL, *t.NAMESPACES_ONLY, *t.LIMITED]
        res = run_suite(suite, detectors=specs, jobs=2, progress=False, cache=False,
                        checks=False, timeout=60.0, sandbox=level)  # fmt: skip
        print(f"{level}: {time.time() - t0:.1f} s", file=sys.stderr)
        deadline = time.time() + 5.0
        while t._leftovers() and time.time() < deadline:
            time.sleep(0.2)
        out[level] = {
            "sandbox": res.meta["sandbox"],
            "rows": [{k: r.get(k) for k in ("detector", "status", "reason", "offset_back")}
                     for r in res.runs],
            "same": t._rows(res, kept) == t._rows(honest, kept),
            "left": [p.name() for p in t._leftovers()],
        }  # fmt: skip
    print("RESULT " + json.dumps(out))


if __name__ == "__main__":
    main()
