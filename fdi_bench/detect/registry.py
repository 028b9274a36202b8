"""Finding detectors: the built-in ``detectors/`` folder, entry points, ``module:Class``.

- Built-ins: every ``detectors/*.py`` (not starting with ``_``) is imported as
  ``fdi_bench.detectors.<module>`` and each ``Detector`` subclass defined there with a
  ``name`` is registered (as benchopt scans ``solvers/``).
- Installed packages register classes in the entry-point group ``fdi_bench.detectors``
  (``name = "package.module:Class"``), loaded only when listed or asked for.
- ``"package.module:Class"`` is accepted anywhere a name is.

A module or entry point that fails to load becomes a ``failed`` entry with its reason; it
never breaks the others. A name found twice is reported; the first one found wins.
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import importlib.util
import re
import traceback
from dataclasses import dataclass

from fdi_bench.detect.detector import Detector
from fdi_bench.resources import builtin_detectors, package_folder

__all__ = ["Entry", "DetectorSpecError", "list_detectors", "get_detector", "parse_spec"]

ENTRY_POINT_GROUP = "fdi_bench.detectors"
_PACKAGE = "fdi_bench.detectors"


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
        return self.cls is not None and not self.duplicate_of

    @property
    def status(self) -> str:
        if self.cls is None:
            return "failed"
        return "duplicate" if self.duplicate_of else "ok"


def _short_error(exc: BaseException) -> str:
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" ({last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _classes_in(module) -> list[type]:
    out = []
    for obj in vars(module).values():
        if (
            isinstance(obj, type)
            and issubclass(obj, Detector)
            and obj is not Detector
            and obj.__module__ == module.__name__
            and getattr(obj, "name", "")
        ):
            out.append(obj)
    return out


def _builtin_entries() -> list[Entry]:
    entries = []
    try:
        pkg = builtin_detectors()
    except Exception as exc:  # a broken __init__ must not break listing
        return [Entry("<builtin>", "builtin", _PACKAGE, error=_short_error(exc))]
    for path in sorted(package_folder("detectors").glob("*.py")):
        if path.name.startswith("_"):
            continue
        modname = f"{pkg.__name__}.{path.stem}"
        try:
            module = importlib.import_module(modname)
        except Exception as exc:
            entries.append(
                Entry(path.stem, f"builtin:{path.stem}", modname, error=_short_error(exc))
            )
            continue
        for cls in _classes_in(module):
            entries.append(
                Entry(cls.name, f"builtin:{path.stem}", f"{modname}:{cls.__name__}", cls=cls)
            )
    return entries


def _load_target(target: str) -> type:
    modname, _, attr = target.partition(":")
    if not modname or not attr:
        raise DetectorSpecError(f"{target!r} is not of the form 'package.module:Class'")
    module = importlib.import_module(modname)
    obj = module
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and issubclass(obj, Detector)):
        raise TypeError(f"{target} is not a subclass of fdi_bench.detect.detector.Detector")
    return obj


def _entry_point_entries() -> list[Entry]:
    entries = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        origin = f"entry-point:{dist.name if dist else '?'}"
        try:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, Detector)):
                raise TypeError(
                    f"{ep.value} is not a subclass of fdi_bench.detect.detector.Detector"
                )
        except Exception as exc:
            entries.append(Entry(ep.name, origin, ep.value, error=_short_error(exc)))
            continue
        entries.append(Entry(ep.name, origin, ep.value, cls=cls))
    return entries


def list_detectors() -> list[Entry]:
    """Every detector found, built-ins first, with failures and duplicates marked."""
    seen: dict[str, Entry] = {}
    out = []
    for e in [*_builtin_entries(), *_entry_point_entries()]:
        if e.cls is not None and e.name in seen:
            e = Entry(e.name, e.origin, e.target, e.cls, duplicate_of=seen[e.name].origin)
        elif e.cls is not None:
            seen[e.name] = e
        out.append(e)
    return out


_SPEC = re.compile(r"^(?P<name>[^\[\]]+?)(?:\[(?P<params>.*)\])?$")


def parse_spec(spec: str) -> tuple[str, dict]:
    """Split ``"name[k=v,...]"`` into the name and literal parameters."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise DetectorSpecError(f"cannot read detector spec {spec!r}; expected NAME[k=v,...]")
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


def get_detector(name_or_spec: str | type, **params) -> Detector:
    """Instantiate a detector by registry name, ``module:Class`` or ``name[k=v,...]``.

    Keyword ``params`` override those in the spec.
    """
    if isinstance(name_or_spec, type):
        cls = name_or_spec
        spec_params: dict = {}
    else:
        name, spec_params = parse_spec(name_or_spec)
        cls = None
        if ":" in name:
            try:
                cls = _load_target(name)
            except DetectorSpecError:
                raise
            except Exception as exc:
                raise PluginLoadError(f"cannot load {name}: {_short_error(exc)}") from None
        else:
            entries = list_detectors()
            for e in entries:
                if e.name == name and e.cls is not None and not e.duplicate_of:
                    cls = e.cls
                    break
            if cls is None:
                failed = [e for e in entries if e.name == name and e.cls is None]
                if failed:
                    raise PluginLoadError(f"detector {name!r} failed to load: {failed[0].error}")
                known = sorted({e.name for e in entries if e.cls is not None})
                import difflib

                close = difflib.get_close_matches(name, known, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise DetectorSpecError(
                    f"unknown detector {name!r}{hint}; available: {', '.join(known)}"
                )
    merged = {**spec_params, **params}
    allowed = cls._param_names()
    bad = [k for k in merged if k not in allowed]
    if bad:
        raise DetectorSpecError(
            f"{cls.name or cls.__name__}: unknown parameter(s) {', '.join(bad)}; "
            f"allowed: {', '.join(allowed) or 'none'}"
        )
    return cls(**merged)
