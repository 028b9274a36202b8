"""Where the user-facing folders are: ``scenarios/``, ``detectors/`` and the user cache.

In a source checkout the built-in folders sit at the top level of the repository; a wheel
maps them into the package as ``fdi_bench/scenarios`` and ``fdi_bench/detectors`` (see
pyproject.toml). What fdi-bench computes and keeps between runs (the record store and
numba's compiled kernels) lives in one user cache folder, never in the package.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import os
import sys
import types
from pathlib import Path

__all__ = [
    "package_folder",
    "scenario_dirs",
    "suite_dirs",
    "builtin_detectors",
    "builtin_package",
    "dropin_package",
    "refresh_dropins",
    "extra_dirs",
    "cache_dir",
    "records_dir",
    "numba_cache_dir",
    "kernel_fingerprint",
    "use_numba_cache_dir",
    "kernels_keyed_by_module",
]

CACHE_ENV = "FDI_BENCH_CACHE_DIR"
DETECTOR_PATH_ENV = "FDI_BENCH_DETECTOR_PATH"
EVALUATOR_PATH_ENV = "FDI_BENCH_EVALUATOR_PATH"

_PKG = Path(__file__).resolve().parent


def package_folder(name: str) -> Path:
    """The built-in ``scenarios`` or ``detectors`` folder, installed or in a checkout."""
    inside = _PKG / name
    if inside.is_dir():
        return inside
    return _PKG.parent / name


def extra_dirs(var: str) -> list[Path]:
    """The folders listed in the environment variable ``var`` (``os.pathsep``-separated)."""
    raw = os.environ.get(var, "")
    return [Path(p) for p in raw.split(os.pathsep) if p]


def scenario_dirs() -> list[Path]:
    """Folders searched for ``<id>.toml``: ``$FDI_BENCH_SCENARIO_PATH`` first, then built-ins."""
    return [*extra_dirs("FDI_BENCH_SCENARIO_PATH"), package_folder("scenarios")]


def suite_dirs() -> list[Path]:
    return [d / "suites" for d in scenario_dirs()]


def dropin_package(folder: str, env: str):
    """``fdi_bench.dropin_<folder>``: a package whose modules are the ``*.py`` files of the
    folders listed in ``$env``, so a drop-in loads as ``fdi_bench.dropin_detectors.<stem>``
    in any process that has the same environment (worker and contestant processes inherit
    it), without putting those folders on ``sys.path`` where they could shadow a library.
    Its search path is read from the environment again on every call."""
    name = f"fdi_bench.dropin_{folder}"
    mod = sys.modules.get(name)
    if mod is None:
        mod = types.ModuleType(name, f"Drop-in {folder} from ${env}.")
        mod.__path__ = []
        mod.__package__ = name
        sys.modules[name] = mod
    paths = [str(d.resolve()) for d in extra_dirs(env) if d.is_dir()]
    if list(mod.__path__) != paths:
        mod.__path__[:] = paths
        importlib.invalidate_caches()
    return mod


def refresh_dropins() -> None:
    """Both drop-in packages (detectors, evaluators) on this environment's folders."""
    dropin_package("detectors", DETECTOR_PATH_ENV)
    dropin_package("evaluators", EVALUATOR_PATH_ENV)


def cache_dir() -> Path:
    """The user cache folder: ``$FDI_BENCH_CACHE_DIR``, else the platform's user cache
    (``~/.cache/fdi-bench`` on Linux, from platformdirs)."""
    raw = os.environ.get(CACHE_ENV, "")
    if raw:
        return Path(raw).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("fdi-bench", appauthor=False))


def records_dir() -> Path:
    """The shared record store that ``fdi-bench run`` reuses by default."""
    return cache_dir() / "records"


def numba_cache_dir() -> Path:
    """Where numba keeps the compiled kernels (``NUMBA_CACHE_DIR``): out of the package
    folder, so that a reinstall, or a switch to an editable install, leaves nothing behind;
    and one folder per version of the package's kernel code (:func:`kernel_fingerprint`),
    because numba checks only a kernel's own file and would otherwise keep serving a
    kernel that inlined an older helper from another module."""
    return cache_dir() / "numba" / kernel_fingerprint()


def kernel_fingerprint() -> str:
    """A hash of the package's source files that define numba kernels."""
    h = hashlib.sha256()
    for path in sorted(_PKG.rglob("*.py")):
        data = path.read_bytes()
        if b"njit" in data:
            h.update(path.relative_to(_PKG).as_posix().encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:16]


def use_numba_cache_dir() -> None:
    """Point numba at :func:`numba_cache_dir` unless the user chose a folder: through the
    environment (which worker and contestant processes inherit), and numba's config if
    numba is already imported."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    os.environ["NUMBA_CACHE_DIR"] = str(numba_cache_dir())
    config = getattr(sys.modules.get("numba"), "config", None)
    if config is not None and not getattr(config, "CACHE_DIR", ""):
        config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


def kernels_keyed_by_module() -> None:
    """Name a plug-in's cached kernels by its module as well as its file.

    numba names a kernel's cache files by the file's stem and the function, not by the
    module that imported it, so one plug-in file loaded as a drop-in
    (``fdi_bench.dropin_detectors.eso``) and as ``eso:Class`` would share them; loading the
    other route's entry then imports a module this process does not have (``No module
    named ...``). The package's own kernels keep numba's names (one route each)."""
    from numba.core import caching

    init = caching.CacheImpl.__init__
    if getattr(init, "fdi_bench_keyed", False):
        return

    @functools.wraps(init)
    def keyed(self, py_func):
        init(self, py_func)
        module = str(getattr(py_func, "__module__", "") or "")
        if module.startswith("fdi_bench.") and not module.startswith("fdi_bench.dropin_"):
            return
        tag = hashlib.sha256(module.encode()).hexdigest()[:8]
        self._filename_base = f"{tag}-{self._filename_base}"

    keyed.fdi_bench_keyed = True
    caching.CacheImpl.__init__ = keyed


def builtin_package(folder: str = "detectors"):
    """``fdi_bench.<folder>`` (``detectors``, ``evaluators``): a real subpackage when
    installed, mapped in a checkout.

    Called when ``fdi_bench`` is imported, so that pickled built-ins load in a fresh
    process from a source checkout too.
    """
    name = f"fdi_bench.{folder}"
    if name in sys.modules:
        return sys.modules[name]
    path = package_folder(folder)
    if (path / "__init__.py").is_file():
        spec = importlib.util.spec_from_file_location(
            name, path / "__init__.py", submodule_search_locations=[str(path)]
        )
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(name)


def builtin_detectors():
    """``fdi_bench.detectors`` (see :func:`builtin_package`)."""
    return builtin_package("detectors")
