"""Parameters the scikit-learn way, shared by detectors and evaluators.

Keyword-only constructor parameters stored unchanged; ``get_params`` reads the signature,
``clone`` deep-copies, ``display_name`` is ``name[non-default=...]``.
"""

from __future__ import annotations

import copy
import inspect
from typing import Any, ClassVar, Self

import numpy as np

from fdi_bench.validation import check_number

__all__ = ["Parameterized"]


def _format_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return repr(v) if isinstance(v, str) else str(v)


class Parameterized:
    """Base of everything a spec names: ``name`` plus keyword-only parameters."""

    name: ClassVar[str] = ""

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
        ]

    @classmethod
    def _defaults(cls) -> dict[str, Any]:
        sig = inspect.signature(cls.__init__)
        return {p.name: p.default for p in sig.parameters.values() if p.default is not p.empty}

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters, as given."""
        return {name: getattr(self, name) for name in self._param_names()}

    def clone(self) -> Self:
        """A new, un-reset copy with the same parameters (deep copies: a mutable
        parameter is never shared)."""
        return type(self)(**copy.deepcopy(self.get_params()))

    @property
    def display_name(self) -> str:
        """``name`` followed by the non-default parameters, e.g. ``diff-residual[mu_F=0.1]``
        or ``cusum[k=0.25]``."""
        defaults = self._defaults()
        changed = [
            f"{k}={_format_value(v)}"
            for k, v in self.get_params().items()
            if k not in defaults or defaults[k] != v
        ]
        base = self.name or type(self).__name__
        return f"{base}[{','.join(changed)}]" if changed else base

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    def _check_number(self, name: str, *, low: float = 0.0, strict: bool = False) -> float:
        """The parameter ``name`` as a finite float >= ``low`` (> with ``strict``), or a
        ValueError naming the object and the parameter."""
        v = getattr(self, name)
        try:
            return float(check_number(v, low=low, low_open=strict))
        except ValueError:
            raise ValueError(
                f"{self.display_name}: {name} must be a number {'>' if strict else '>='} "
                f"{low:g}, got {v!r}"
            ) from None

    def _check_numbers(
        self, name: str, length: int, *, low: float | None = 0.0, strict: bool = False
    ) -> np.ndarray:
        """The parameter ``name`` as ``length`` finite floats, each >= ``low`` (> with
        ``strict``; ``low=None``: any sign), or a ValueError naming object and parameter."""
        v = getattr(self, name)
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        msg = f"{self.display_name}: {name} must be {length} numbers{bound}, got {v!r}"
        try:
            items = [float(check_number(x, low=low, low_open=strict)) for x in v]
        except (TypeError, ValueError):
            raise ValueError(msg) from None
        if len(items) != length:
            raise ValueError(msg)
        return np.array(items)
