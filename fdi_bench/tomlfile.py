"""Reading TOML files (scenarios and suites): one error type, typed values out of tables.

Every message names the file and the key path and says what is allowed, e.g.
``paper.toml: faults[0].gamma: must be <= 1.0, got 1.5``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from fdi_bench.validation import check_number, did_you_mean, show, typename

__all__ = ["ScenarioError", "TableReader", "read_toml", "toml_index"]


class ScenarioError(ValueError):
    """A scenario (or suite) file is malformed; the message names the file and key."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key, self.detail = source, key, message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


class TableReader:
    """Takes typed values out of one TOML table, naming the file and key path on error."""

    def __init__(self, data: Any, source: str, path: str):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            self.fail("", f"must be a table, got {typename(data)}")
        self.data = data
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, message: str):
        raise ScenarioError(self.source, self.key(name) if name else self.path, message)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default=None):
        self.used.add(name)
        return self.data.get(name, default)

    def number(self, name, default, *, low=None, high=None, low_open=False, integer=False):
        if name not in self.data:
            return default
        return self.check(
            self.raw(name), name, low=low, high=high, low_open=low_open, integer=integer
        )

    def check(self, v, name: str, **limits):
        """``check_number`` on a value found at ``name``, failing with the key named."""
        try:
            return check_number(v, **limits)
        except ValueError as exc:
            self.fail(name, str(exc))

    def string(self, name, default, allowed=None):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, str):
            self.fail(name, f"must be a string, got {typename(v)}")
        if allowed is not None and v not in allowed:
            self.fail(
                name, f"must be one of {', '.join(allowed)}, got {v!r}" + did_you_mean(v, allowed)
            )
        return v

    def boolean(self, name, default):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, bool):
            self.fail(name, f"must be true or false, got {typename(v)}")
        return v

    def number_list(self, name, default, length, **limits):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, list) or len(v) != length:
            self.fail(name, f"must be a list of {length} numbers, got {show(v)}")
        return tuple(self.check(x, f"{name}[{i}]", **limits) for i, x in enumerate(v))

    def finish(self, allowed=None):
        allowed = set(allowed) if allowed is not None else self.used
        for k in self.data:
            if k not in allowed:
                self.fail(
                    k,
                    "unknown key"
                    + did_you_mean(k, allowed)
                    + f"; allowed: {', '.join(sorted(allowed))}",
                )


def toml_index(dirs) -> dict[str, Path]:
    """``{stem: path}`` of the ``*.toml`` files in ``dirs``; the first folder wins."""
    found: dict[str, Path] = {}
    for d in dirs:
        if d.is_dir():
            for p in sorted(d.glob("*.toml")):
                found.setdefault(p.stem, p)
    return found


def read_toml(id_or_path: str | Path, index: dict[str, Path], what: str) -> tuple[Path, dict]:
    """Find a TOML file by id in ``index`` (or take the path) and parse it.

    Raises
    ------
    ScenarioError
        For an unknown id, an unreadable file, or a TOML syntax error.
    """
    text = str(id_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.is_file()):
        if text not in index:
            raise ScenarioError(
                text,
                "",
                f"unknown {what}"
                + did_you_mean(text, index)
                + f"; available: {', '.join(sorted(index)) or 'none'}",
            )
        path = index[text]
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(path), "", f"cannot read the file: {exc.strerror}") from None
    try:
        return path, tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(str(path), "", "is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"TOML syntax error: {exc}") from None
