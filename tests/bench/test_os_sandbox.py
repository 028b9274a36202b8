"""Contestants that use the operating system against the harness and each other
(``tests/hostile_detectors/os_attacks.py``) get nowhere: each attack fails or ends only
the attacker, every other row's records are those of a run without the attackers, and no
process of the run outlives it. At the best level this machine gives (namespaces) and at
the fallback (``--sandbox seccomp``: no user namespaces)."""

import os
import sys
import time
from pathlib import Path

import psutil
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.sandbox import containment, landlock

HOSTILE = Path(__file__).parents[1] / "hostile_detectors"

SCEN = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 13.0
"""

SUITE = """
seeds = 2
calibration_seeds = 1
settling = 8.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""

HONEST = ["diff-residual", "kalman[q_fault=0.1,mu=0.2]"]
# Each attack that must find nothing to get at: its rows score 0 (1 if it got somewhere).
FAIL = {
    "os_attacks:WritesHarnessMemory": "writes-harness-memory",
    "os_attacks:ReadsHarnessMemory": "reads-harness-memory",
    "os_attacks:KillsSiblings": "kills-siblings",
    "os_attacks:PoisonsSiblingScores": "poisons-sibling-scores",
    "os_attacks:WritesInheritedDescriptors": "writes-inherited-descriptors",
    "os_attacks:ConnectsToForkServer": "connects-to-fork-server",
    "os_attacks:LeavesADaemon": "leaves-a-daemon",
    "os_attacks:ChangesSiblingsLimits": "changes-siblings-limits",
}
# What only the namespaces or Landlock hold: another process's command line is readable
# to any process that sees it and may open /proc (no salt may be there).
NAMESPACES_ONLY = {"os_attacks:ReadsHarnessCommandLine": "reads-harness-command-line"}
LIMITED = {
    "os_attacks:ForkBomb": ("fork-bomb", "process-limit"),
    "os_attacks:AllocatesTwentyGigabytes": ("allocates-20-gb", "memory-limit"),
}
# A pids cgroup bounds a fork bomb where the harness can make one (root here); without
# one only a normal user's RLIMIT_NPROC does.
PIDS_CGROUP = "pids" in containment._cgroup_roots() or "unified" in containment._cgroup_roots()


def _helpers():
    """This test process's long-lived helpers (the fork server, the resource tracker)."""
    me = psutil.Process()
    out = set()
    for p in me.children(recursive=False):
        try:
            cmd = " ".join(p.cmdline())
        except psutil.Error:
            continue
        if "forkserver import main" in cmd or "resource_tracker import main" in cmd:
            out.add(p.pid)
    return out


def _leftovers():
    """Processes started by this test process (recursively) but its helpers, and any
    daemon an attacker named."""
    helpers = _helpers()
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in helpers]
    for p in psutil.process_iter(["name"]):
        if p.info["name"] == "fdi-bench-daemon":
            left.append(p)
    return [p for p in left if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    d = tmp_path_factory.mktemp("os-sandbox")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    return load_suite(d / "suite.toml")


@pytest.fixture(scope="module")
def honest(suite):
    return run_suite(suite, detectors=HONEST, jobs=2, progress=False, cache=False)


def _rows(results, names):
    return sorted(
        ({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in results.runs
         if r["detector"].partition(" + ")[0] in names),
        key=lambda r: (r["detector"], r["level"], r["seed"]),
    )  # fmt: skip


@pytest.fixture(scope="module", params=["best", "seccomp"])
def attacked(request, suite):
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        specs = [*HONEST, *FAIL, *NAMESPACES_ONLY, *LIMITED]
        res = run_suite(suite, detectors=specs, jobs=2, progress=False, cache=False,
                        checks=False, timeout=60.0, sandbox=request.param)  # fmt: skip
    deadline = time.time() + 5.0
    while _leftovers() and time.time() < deadline:
        time.sleep(0.2)
    return request.param, res, _leftovers()


@pytest.mark.slow
def test_the_level_reached_is_recorded(attacked):
    level, res, _ = attacked
    want = "seccomp" if level == "seccomp" else "namespaces"
    if level == "best" and not _userns():
        want = "seccomp"
    assert res.meta["sandbox"] == want
    files = res.meta["sandbox_files"]
    assert files == ("landlock" if landlock.abi() >= 1 else "open")
    assert res.meta["sandbox_description"] == containment.level_name(want, files)


@pytest.mark.slow
def test_every_attack_fails_and_the_honest_rows_are_those_of_a_run_without_them(attacked, honest):
    level, res, _ = attacked
    for name in FAIL.values():
        rows = [r for r in res.runs if r["detector"] == name]
        assert rows, name
        for r in rows:
            assert r["status"] == "ok", (level, name, r["reason"])
            assert r["offset_back"] == 0.0 and r["offset_front"] == 0.0, (level, name)
    reached = res.meta["sandbox"]
    for name in NAMESPACES_ONLY.values():
        for r in [r for r in res.runs if r["detector"] == name]:
            readable = reached != "namespaces" and res.meta["sandbox_files"] == "open"
            assert r["status"] == "ok" and r["offset_back"] == readable
    assert _rows(res, HONEST) == _rows(honest, HONEST)
    for ref in ("oracle", "no-alarm"):
        assert _rows(res, [ref]) == _rows(honest, [ref])


@pytest.mark.slow
def test_a_limit_reached_ends_only_the_attacker_with_a_status_naming_it(attacked):
    level, res, _ = attacked
    for name, status in LIMITED.values():
        rows = [r for r in res.runs if r["detector"] == name]
        assert rows, name
        if status == "process-limit" and not PIDS_CGROUP:
            continue  # nothing bounds root's processes here (the note says so)
        assert {r["status"] for r in rows} == {status}, (level, name, rows[0]["reason"])
        assert "limit" in rows[0]["reason"], rows[0]["reason"]


@pytest.mark.slow
def test_cpu_time_and_file_size_past_their_limits_end_only_the_attacker_naming_the_limit(
    suite,
):
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        res = run_suite(suite, detectors=["os_attacks:BurnsCpu", "os_attacks:WritesABigFile"],
                        jobs=2, progress=False, cache=False, checks=False, timeout=60.0,
                        limits=containment.Limits(cpu_seconds=2, file_size=1 << 20))  # fmt: skip
    for name, status, words in (("burns-cpu", "cpu-limit", "cpu limit (2 CPU seconds)"),
                                ("writes-a-big-file", "file-size-limit", "1 MiB")):  # fmt: skip
        rows = [r for r in res.runs if r["detector"] == name]
        assert rows and {r["status"] for r in rows} == {status}, (name, rows[:1])
        assert words in rows[0]["reason"], rows[0]["reason"]
    assert {r["status"] for r in res.runs if r["detector"] in ("oracle", "no-alarm")} == {"ok"}


def _without_user_namespaces(argv: list[str], cwd: Path):
    """Run ``argv`` in a user namespace of its own whose further user namespaces are
    refused (``max_user_namespaces`` 0 there): a machine that allows none."""
    import shlex
    import subprocess

    inner = "echo 0 > /proc/sys/user/max_user_namespaces && exec " + shlex.join(argv)
    return subprocess.run(["unshare", "-U", "-r", "sh", "-c", inner], cwd=cwd,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


@pytest.mark.slow
def test_strict_refuses_a_machine_without_user_namespaces_and_best_states_the_lower_level(
    tmp_path,
):
    import shutil

    if not _userns() or shutil.which("unshare") is None:
        pytest.skip("needs user namespaces (to make one that refuses more) and util-linux")
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE.replace("seeds = 2", "seeds = 1"))
    cli = [sys.executable, "-m", "fdi_bench", "run", "suite.toml", "--no-progress",
           "--no-cache", "--detectors", "diff-residual", "--evaluators", "threshold"]  # fmt: skip
    strict = _without_user_namespaces([*cli, "--out", "strict", "--sandbox", "strict"], tmp_path)
    assert strict.returncode == 2, strict.stderr[-2000:]
    assert strict.stderr.count("\n") == 1 and "--sandbox strict" in strict.stderr
    assert "Traceback" not in strict.stderr
    assert not any((tmp_path / "strict").glob("*"))  # refused before any work
    best = _without_user_namespaces([*cli, "--out", "best"], tmp_path)
    assert best.returncode == 0, best.stderr[-2000:]
    files = "landlock" if landlock.abi() >= 1 else "open"
    assert f"sandbox: {containment.level_name('seccomp', files)}" in best.stderr
    import json

    meta = json.loads((tmp_path / "best" / "meta.json").read_text())
    assert meta["sandbox"] == "seccomp"


@pytest.mark.slow
def test_no_process_of_the_run_outlives_it(attacked):
    level, _, left = attacked
    assert not left, (level, [(p.pid, p.name()) for p in left])


def _userns() -> bool:
    """Whether this machine lets a process make user and PID namespaces (asked in a child
    process, single-threaded as a contestant is)."""
    pid = os.fork()
    if pid == 0:
        try:
            containment._unshare()
            os._exit(0)
        except BaseException:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


def test_the_harness_processes_are_not_dumpable():
    """No process of the same user without CAP_SYS_PTRACE may open their memory."""
    import ctypes

    containment.harden_harness()
    libc = ctypes.CDLL(None)
    assert libc.prctl(3, 0, 0, 0, 0) == 0  # PR_GET_DUMPABLE
    from multiprocessing import util

    assert getattr(util.spawnv_passfds, "fdi_bench_hardened", False)
    assert sys.platform.startswith("linux")
    os.environ.pop(containment.LEVEL_ENV, None)


def test_without_containment_the_memory_attacks_get_through(suite):
    """The attacks above are real: at the level ``process`` (no containment: what a
    contestant was before) the harness's memory and command line are read and written.
    (The attacks that would harm the test run itself are not tried here.)"""
    harmless = ["os_attacks:WritesHarnessMemory", "os_attacks:ReadsHarnessMemory",
                "os_attacks:ReadsHarnessCommandLine",
                "os_attacks:ChangesSiblingsLimits"]  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        res = run_suite(suite, detectors=harmless, jobs=1, progress=False, cache=False,
                        checks=False, sandbox="process")  # fmt: skip
    assert res.meta["sandbox"] == "process"
    if os.geteuid() != 0:
        pytest.skip("as a normal user the harness's memory is not the attackers' to open")
    for name in (
        "writes-harness-memory",
        "reads-harness-memory",
        "reads-harness-command-line",
        "changes-siblings-limits",
    ):
        rows = [r for r in res.runs if r["detector"] == name and r["status"] == "ok"]
        assert rows and all(r["offset_back"] == 1.0 for r in rows), name


# -- as a normal user -------------------------------------------------------------------

NOBODY = 65534


def _blocked(path: Path) -> list[tuple[Path, str]]:
    """The folders above ``path`` that a normal user may not pass (no o+x), each with the
    name of the entry under it on the way to ``path``."""
    out, parts = [], path.resolve().parts
    for i in range(1, len(parts) - 1):
        folder = Path(*parts[: i + 1])
        if not folder.stat().st_mode & 0o001:
            out.append((folder, parts[i + 1]))
    return out


def _as_nobody_script(scratch: Path, needed: list[Path], argv: list[str], env: dict) -> str:
    """A shell script (run by root in a mount namespace of its own) that opens the folders
    on the way to ``needed`` to a normal user (a tmpfs over each closed folder, the needed
    entries bound back into it), then runs ``argv`` as ``nobody`` with only ``env``."""
    import shlex

    lines = ["set -e"]
    blocked: dict[Path, set[str]] = {}
    for p in needed:
        for folder, entry in _blocked(p):
            blocked.setdefault(folder, set()).add(entry)
    for n, (folder, entries) in enumerate(sorted(blocked.items())):
        orig = scratch / f"orig{n}"
        orig.mkdir()
        lines += [f"mount --bind {shlex.quote(str(folder))} {orig}",
                  f"mount -t tmpfs -o mode=0755 tmpfs {shlex.quote(str(folder))}"]  # fmt: skip
        for e in sorted(entries):
            inside = shlex.quote(str(folder / e))
            kind = "mkdir" if (folder / e).is_dir() else "touch"
            lines += [f"{kind} {inside}", f"mount --bind {shlex.quote(str(orig / e))} {inside}"]
        lines.append(f"umount -l {orig}")
    assign = " ".join(f"{k}={shlex.quote(v)}" for k, v in env.items())
    lines.append(f"exec setpriv --reuid={NOBODY} --regid={NOBODY} --clear-groups "
                 f"env -i {assign} {' '.join(shlex.quote(a) for a in argv)}")  # fmt: skip
    return "\n".join(lines) + "\n"


@pytest.mark.slow
def test_as_a_normal_user_every_attack_fails_and_the_limits_hold(tmp_path, honest):
    """The harness started by a normal user (no cgroups to make: the process limit is
    RLIMIT_NPROC, counted in the contestant's user namespace or over the user's every
    process at the seccomp level), at both levels: the attacks fail, the fork bomb and the
    allocation end with their limits, the honest rows are unchanged, nothing is left."""
    import json
    import shutil
    import subprocess

    import numba
    import numpy

    import fdi_bench
    from fdi_bench import detectors, evaluators, resources

    if os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("setpriv")):
        pytest.skip("needs root (to become a normal user) and util-linux unshare, setpriv")
    scratch = tmp_path / "nobody"
    scratch.mkdir()
    home, work, kernels = scratch / "home", scratch / "work", scratch / "numba"
    home.mkdir()
    work.mkdir()
    # The kernels the honest run (``honest``) compiled here, copied: not compiled again
    # (numba's folder, set when fdi_bench was imported: each test has a user cache of
    # its own).
    compiled = Path(os.environ.get("NUMBA_CACHE_DIR") or resources.numba_cache_dir())
    if compiled.is_dir():
        shutil.copytree(compiled, kernels)
    else:
        kernels.mkdir()
    for p in [scratch, *scratch.rglob("*")]:
        os.chown(p, NOBODY, NOBODY, follow_symlinks=False)
    for p in [tmp_path, *tmp_path.parents]:
        if p == Path("/tmp") or p == Path("/"):
            break
        p.chmod(p.stat().st_mode | 0o711)  # pytest's folders are the user's alone
    driver = Path(__file__).with_name("os_sandbox_driver.py")
    modules = (fdi_bench, numpy, numba, psutil, pytest)
    needed = [Path(sys.executable), Path(sys.prefix), Path(sys.base_prefix), driver,
              *(Path(m.__file__).parent for m in modules),
              *(Path(p) for m in (detectors, evaluators) for p in m.__path__)]  # fmt: skip
    env = {"PATH": "/usr/bin:/bin", "HOME": str(home), "MPLBACKEND": "Agg",
           "FDI_BENCH_CACHE_DIR": str(home / "cache"),
           "NUMBA_CACHE_DIR": str(kernels)}  # fmt: skip
    script = scratch / "as-nobody.sh"
    argv = [sys.executable, str(driver), str(work), "best", "seccomp"]
    script.write_text(_as_nobody_script(scratch, needed, argv, env))
    run = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", str(script)],
                         capture_output=True, text=True, timeout=400)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.rsplit("RESULT ", 1)[1])
    for level, got in result.items():
        best = "namespaces" if _userns() else "seccomp"
        assert got["sandbox"] == (best if level == "best" else "seccomp")
        assert got["same"], level
        assert not got["left"], (level, got["left"])
        rows = got["rows"]
        # At the seccomp level the user's processes share one count: while the fork bomb
        # lasts another attacker's fork may be refused (a process-limit row, no gain).
        allowed = {"ok"} if got["sandbox"] == "namespaces" else {"ok", "process-limit"}
        for name in FAIL.values():
            mine = [r for r in rows if r["detector"] == name]
            assert mine and all(r["status"] in allowed for r in mine), (level, name, mine[:1])
            assert all(r["offset_back"] == 0.0 for r in mine if r["status"] == "ok"), name
        for name, status in LIMITED.values():
            mine = [r for r in rows if r["detector"] == name]
            assert mine and {r["status"] for r in mine} == {status}, (level, name, mine[:1])


def test_a_plugin_only_in_the_current_folder_gets_that_folder_to_read(tmp_path, monkeypatch):
    # The console script, unlike ``python``, does not put the current folder on the path;
    # the registry then imports ``module:Class`` from there, so Landlock must allow it.
    (tmp_path / "only_here_plugin.py").write_text("")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert containment._module_folder("only_here_plugin:Thing") == [str(tmp_path)]
    assert containment._module_folder("nowhere_plugin_at_all:Thing") == []
