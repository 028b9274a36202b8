"""Finding detectors: the built-in ``detectors/`` folder, drop-in folders, entry points,
``module:Class``.

- Built-ins: every ``detectors/*.py`` (not starting with ``_``) is imported as
  ``fdi_bench.detectors.<module>`` and each ``Detector`` subclass defined there with a
  ``name`` is registered (as benchopt scans ``solvers/``).
- Drop-ins: the same for every ``*.py`` of the folders in ``$FDI_BENCH_DETECTOR_PATH``
  (``--detector-path``), imported as ``fdi_bench.dropin_detectors.<module>``; nothing to
  install, and an edit counts on the next run.
- Installed packages register classes in the entry-point group ``fdi_bench.detectors``
  (``name = "package.module:Class"``), loaded only when listed or asked for.
- ``"package.module:Class"`` is accepted anywhere a name is; a module in the current
  folder is found too (the folder is searched last, so it shadows no library).

A module or entry point that fails to load (raises, or calls ``sys.exit``) becomes a
``failed`` entry with its reason; it never breaks the others, and what it prints goes to
stderr. A name found twice is reported; the first one found wins.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import importlib.metadata
import importlib.util
import os
import re
import sys
import traceback
from dataclasses import dataclass

from fdi_bench.detect.detector import Detector
from fdi_bench.resources import (
    DETECTOR_PATH_ENV,
    builtin_package,
    dropin_package,
    extra_dirs,
    package_folder,
)

__all__ = [
    "Kind",
    "DETECTORS",
    "Entry",
    "DetectorSpecError",
    "PluginLoadError",
    "list_detectors",
    "get_detector",
    "parse_spec",
    "spec_with",
    "builtin_modules",
    "dropin_modules",
    "module_entries",
    "entry_point_entries",
    "merge_entries",
    "find_entry",
    "summary",
]

ENTRY_POINT_GROUP = "fdi_bench.detectors"


@dataclass(frozen=True)
class Kind:
    """What a registry holds: detectors, or (``fdi_bench.evaluate``) evaluators."""

    noun: str  # "detector"
    base: type  # the class every entry subclasses
    folder: str  # built-ins: the top-level folder, shipped as fdi_bench.<folder>
    group: str  # entry-point group
    path_env: str = ""  # drop-in folders, os.pathsep-separated

    @property
    def package(self) -> str:
        return f"fdi_bench.{self.folder}"

    @property
    def dropin_package(self) -> str:
        return f"fdi_bench.dropin_{self.folder}"

    @property
    def base_path(self) -> str:
        return f"{self.base.__module__}.{self.base.__qualname__}"


class DetectorSpecError(ValueError):
    """An unknown detector, a failed plug-in, or bad parameters in a spec."""


class PluginLoadError(DetectorSpecError):
    """The detector exists but its code failed to import or is not a Detector."""


@dataclass(frozen=True)
class Entry:
    """One line of ``fdi-bench list``: a detector, or a plug-in that failed to load."""

    name: str
    origin: str  # "builtin:<module>", "entry-point:<dist>" or "spec"
    target: str  # "module:Class"
    cls: type | None = None
    error: str = ""
    duplicate_of: str = ""

    @property
    def ok(self) -> bool:
        return not self.error and not self.duplicate_of

    @property
    def status(self) -> str:
        if self.error:
            return "failed"
        return "duplicate" if self.duplicate_of else "ok"


DETECTORS = Kind("detector", Detector, "detectors", ENTRY_POINT_GROUP, DETECTOR_PATH_ENV)


@contextlib.contextmanager
def _importing():
    """Plug-in code at import: its output goes to stderr; ``sys.exit`` or a bare
    ``BaseException`` becomes an ordinary error (Ctrl-C still stops the program). Its
    kernels are cached under its module's name (one file may come by two routes)."""
    from fdi_bench.resources import kernels_keyed_by_module

    kernels_keyed_by_module()
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    except (Exception, KeyboardInterrupt):
        raise
    except SystemExit as exc:
        raise _ImportFailed(f"called sys.exit({exc.code!r}) at import") from None
    except BaseException as exc:
        raise _ImportFailed(f"{type(exc).__name__} at import: {exc}") from None


class _ImportFailed(Exception):
    pass


_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")  # :class:`x` (numpydoc's roles): x
_LITERAL = re.compile(r"``([^`]+)``|`([^`]+)`")
_EMPHASIS = re.compile(r"(?<![\w*])\*([^*\s][^*]*?)\*(?![\w*])")
_SENTENCE_END = re.compile(r"[.!?](?=\s+[A-Z]|$)")


def summary(doc: str | None) -> str:
    """The first sentence of a docstring, whole, as plain text (no reST markup): what a
    listing shows of a class."""
    paragraph = " ".join((doc or "").strip().split("\n\n", 1)[0].split())
    text = _ROLE.sub(r"\1", paragraph)
    text = _LITERAL.sub(lambda m: m.group(1) or m.group(2), text)
    text = _EMPHASIS.sub(r"\1", text)
    end = _SENTENCE_END.search(text)
    return text[: end.end()] if end else text


def _short_error(exc: BaseException) -> str:
    if isinstance(exc, _ImportFailed):
        return str(exc)
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" ({last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _classes_in(module, base: type = Detector) -> list[type]:
    out = []
    for obj in vars(module).values():
        if (
            isinstance(obj, type)
            and issubclass(obj, base)
            and obj is not base
            and obj.__module__ == module.__name__
            and getattr(obj, "name", "")
        ):
            out.append(obj)
    return out


def builtin_modules(kind: Kind = DETECTORS) -> list[str]:
    """The module names of the built-in ``detectors/*.py`` (or another kind's folder),
    found without importing them."""
    return [
        f"{kind.package}.{path.stem}"
        for path in sorted(package_folder(kind.folder).glob("*.py"))
        if not path.name.startswith("_")
    ]


def module_entries(modname: str, kind: Kind = DETECTORS, origin: str = "builtin") -> list[Entry]:
    """The entries one built-in (or drop-in) module defines (a failed entry if it does not
    import)."""
    stem = modname.rsplit(".", 1)[-1]
    try:
        with _importing():
            builtin_package(kind.folder)
            if origin == "dropin":
                _forget_if_moved(modname, dropin_package(kind.folder, kind.path_env))
            module = importlib.import_module(modname)
    except Exception as exc:  # a broken module must not break listing
        return [Entry(stem, f"{origin}:{stem}", modname, error=_short_error(exc))]
    return [
        Entry(cls.name, f"{origin}:{stem}", f"{modname}:{cls.__name__}", cls=cls)
        for cls in _classes_in(module, kind.base)
    ]


def _forget_if_moved(modname: str, package) -> None:
    """Drop a drop-in module imported earlier in this process from a file that is no
    longer the one its folders give (another ``--detector-path``, a folder removed), so
    that it is imported again from the right one."""
    mod = sys.modules.get(modname)
    if mod is None:
        return
    stem = modname.rsplit(".", 1)[-1]
    current = next((os.path.join(d, f"{stem}.py") for d in package.__path__
                    if os.path.isfile(os.path.join(d, f"{stem}.py"))), None)  # fmt: skip
    if current is None or os.path.realpath(getattr(mod, "__file__", "") or "") != (
        os.path.realpath(current)
    ):
        del sys.modules[modname]


def builtin_entries(kind: Kind = DETECTORS) -> list[Entry]:
    return [e for modname in builtin_modules(kind) for e in module_entries(modname, kind)]


def dropin_modules(kind: Kind = DETECTORS) -> list[str]:
    """The module names of the drop-in ``*.py`` files (``$FDI_BENCH_DETECTOR_PATH``),
    found without importing them; a name in two folders is the first folder's."""
    if not kind.path_env:
        return []
    stems: list[str] = []
    for folder in extra_dirs(kind.path_env):
        for path in sorted(folder.glob("*.py")) if folder.is_dir() else ():
            if not path.name.startswith("_") and path.stem.isidentifier():
                if path.stem not in stems:
                    stems.append(path.stem)
    return [f"{kind.dropin_package}.{stem}" for stem in stems]


def dropin_entries(kind: Kind = DETECTORS) -> list[Entry]:
    return [e for modname in dropin_modules(kind) for e in module_entries(modname, kind, "dropin")]


def _load_target(target: str, kind: Kind = DETECTORS) -> type:
    modname, _, attr = target.partition(":")
    if not modname or not attr:
        raise DetectorSpecError(f"{target!r} is not of the form 'package.module:Class'")
    if modname.startswith(kind.dropin_package + "."):
        _forget_if_moved(modname, dropin_package(kind.folder, kind.path_env))
    with _importing():
        module = _import_module(modname)
    obj = module
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and issubclass(obj, kind.base)):
        raise TypeError(f"{target} is not a subclass of {kind.base_path}")
    return obj


def _import_module(modname: str):
    """``importlib.import_module``; a top-level module not found on the path is looked for
    in the current folder last (the console script, unlike ``python``, does not search it),
    and otherwise the error says where modules are looked for."""
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        top = modname.partition(".")[0]
        if exc.name != top:
            raise
        cwd = os.getcwd()
        if cwd not in sys.path and (
            os.path.isfile(os.path.join(cwd, f"{top}.py"))
            or os.path.isfile(os.path.join(cwd, top, "__init__.py"))
        ):
            sys.path.append(cwd)
            importlib.invalidate_caches()
            return importlib.import_module(modname)
        raise ModuleNotFoundError(
            f"No module named {top!r} on the import path or in the current folder "
            f"({cwd}); add its folder to PYTHONPATH, or put the file in a folder given "
            "to --detector-path (or $FDI_BENCH_DETECTOR_PATH) and use its name",
            name=exc.name,
        ) from None


def entry_point_entries(kind: Kind = DETECTORS) -> list[Entry]:
    """The entries installed packages register (loaded here)."""
    entries = []
    for ep in importlib.metadata.entry_points(group=kind.group):
        dist = getattr(ep, "dist", None)
        origin = f"entry-point:{dist.name if dist else '?'}"
        try:
            with _importing():
                cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, kind.base)):
                raise TypeError(f"{ep.value} is not a subclass of {kind.base_path}")
        except Exception as exc:
            entries.append(Entry(ep.name, origin, ep.value, error=_short_error(exc)))
            continue
        entries.append(Entry(ep.name, origin, ep.value, cls=cls))
    return entries


def merge_entries(entries: list[Entry]) -> list[Entry]:
    """Mark every later entry of a name already found as a duplicate."""
    seen: dict[str, Entry] = {}
    out = []
    for e in entries:
        if not e.error and e.name in seen:
            e = Entry(e.name, e.origin, e.target, e.cls, duplicate_of=seen[e.name].origin)
        elif not e.error:
            seen[e.name] = e
        out.append(e)
    return out


def list_entries(kind: Kind) -> list[Entry]:
    """Every entry of ``kind`` found, built-ins first, failures and duplicates marked."""
    found = [*builtin_entries(kind), *dropin_entries(kind), *entry_point_entries(kind)]
    return merge_entries(found)


def list_detectors() -> list[Entry]:
    """Every detector found, built-ins first, with failures and duplicates marked."""
    return list_entries(DETECTORS)


_SPEC = re.compile(r"^(?P<name>[^\[\]]+?)(?:\[(?P<params>.*)\])?$")


def parse_spec(spec: str) -> tuple[str, dict]:
    """Split ``"name[k=v,...]"`` into the name and literal parameters."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise DetectorSpecError(f"cannot read the spec {spec!r}; expected NAME[k=v,...]")
    params = {}
    raw = m.group("params")
    if raw:
        try:
            call = ast.parse(f"f({raw})", mode="eval").body
            if call.args:
                raise ValueError("positional values")
            for kw in call.keywords:
                try:
                    params[kw.arg] = ast.literal_eval(kw.value)
                except ValueError:
                    raise ValueError(
                        f"the value of {kw.arg} is not a literal: {ast.unparse(kw.value)}"
                    ) from None
        except (SyntaxError, ValueError) as exc:
            raise DetectorSpecError(
                f"cannot read the parameters of {spec!r} ({exc}); use NAME[k=v,...] with "
                "literal values"
            ) from None
    return m.group("name").strip(), params


def spec_with(spec: str, **changes) -> str:
    """``spec`` with some parameters set (a value of None removes the parameter, its
    default then applies), written back as ``name[k=v,...]`` with the values' reprs (so
    that :func:`parse_spec` reads the same literals back)."""
    name, params = parse_spec(spec)
    for k, v in changes.items():
        if v is None:
            params.pop(k, None)
        else:
            params[k] = v
    if not params:
        return name
    return f"{name}[{','.join(f'{k}={v!r}' for k, v in params.items())}]"


def find_entry(name: str, entries: list[Entry], noun: str = "detector") -> Entry:
    """The usable entry called ``name``; PluginLoadError if it failed to load,
    DetectorSpecError (with the closest name) if there is none."""
    for e in entries:
        if e.name == name and e.ok:
            return e
    failed = [e for e in entries if e.name == name and e.error]
    if failed:
        raise PluginLoadError(f"{noun} {name!r} failed to load: {failed[0].error}")
    known = sorted({e.name for e in entries if e.ok})
    import difflib

    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise DetectorSpecError(f"unknown {noun} {name!r}{hint}; available: {', '.join(known)}")


def get_detector(name_or_spec: str | type, **params) -> Detector:
    """Instantiate a detector by registry name, ``module:Class`` or ``name[k=v,...]``.

    Keyword ``params`` override those in the spec.
    """
    return get_instance(name_or_spec, DETECTORS, **params)


def get_instance(name_or_spec: str | type, kind: Kind, **params):
    """An instance of ``kind`` by registry name, ``module:Class`` or ``name[k=v,...]``."""
    if isinstance(name_or_spec, type):
        cls = name_or_spec
        spec_params: dict = {}
    else:
        name, spec_params = parse_spec(name_or_spec)
        cls = None
        if ":" in name:
            try:
                cls = _load_target(name, kind)
            except DetectorSpecError:
                raise
            except Exception as exc:
                raise PluginLoadError(f"cannot load {name}: {_short_error(exc)}") from None
        else:
            cls = find_entry(name, list_entries(kind), kind.noun).cls
    merged = {**spec_params, **params}
    allowed = cls._param_names()
    bad = [k for k in merged if k not in allowed]
    if bad:
        raise DetectorSpecError(
            f"{cls.name or cls.__name__}: unknown parameter(s) {', '.join(bad)}; "
            f"allowed: {', '.join(allowed) or 'none'}"
        )
    return cls(**merged)
