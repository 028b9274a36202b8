"""Row names: what a contestant may call itself, and how two equal names are told apart.

A contestant reports its display name from its own process, so the name is the
contestant's word, not the harness's: it may copy a rival's name or a reference's
(``oracle``), or carry text meant to break a table. A name that could not be shown on one
line of every table is refused (the contestant fails to load, saying why); a name already
taken is kept by whoever has the better claim to it and made unique for the others with a
suffix (``name~2``). The run goes on either way: only specs the user typed twice are the
user's mistake (:func:`fdi_bench.bench.harness.run_suite` raises on those).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

__all__ = ["MAX_NAME_CHARS", "ROW_JOIN", "name_problem", "unique_names"]

MAX_NAME_CHARS = 200

# How a row name joins a detector to its evaluator (entrants.row_name): a detector called
# "x + cusum" would be the row of x with cusum.
ROW_JOIN = " + "

# A cell starting with one of these is a formula to a spreadsheet opening the CSV files.
_FORMULA_START = ("=", "+", "-", "@")


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot be a row name (None: it can).

    A row name is 1 to :data:`MAX_NAME_CHARS` printable ASCII characters (no newline or
    control character, which would split a table's row, and no look-alike of another
    name's letters), with no space at either end (a table would trim it), no
    :data:`ROW_JOIN`, no ``$`` and no leading ``=``, ``+``, ``-`` or ``@``.
    """
    if not isinstance(name, str) or not name.strip():
        return f"must be a non-empty text, got {name!r:.60}"
    if len(name) > MAX_NAME_CHARS:
        return f"must be at most {MAX_NAME_CHARS} characters, got {len(name)}"
    if not (name.isascii() and name.isprintable()):
        return f"must be printable ASCII on one line, got {name!r:.80}"
    if name != name.strip():
        return f"must not start or end with a space, got {name!r:.80}"
    if ROW_JOIN in name:
        return f"must not hold {ROW_JOIN!r} (it joins a detector to its evaluator in a row name)"
    if name.startswith(_FORMULA_START):
        return f"must not start with {name[0]!r} (a spreadsheet reads the cell as a formula)"
    if "$" in name:
        return "must not hold '$' (a figure's legend reads $...$ as mathematics)"
    return None


def unique_names(
    names: Sequence[str], claims: Sequence[int], taken: Iterable[str] = ()
) -> list[str]:
    """``names`` made distinct from each other and from ``taken`` (the references').

    ``claims`` ranks each name's claim to itself, lower first: an entrant keeps its name
    unless one with a better claim (or, with an equal one, listed earlier) holds it or it
    is in ``taken``; it is then called ``name~k``, the smallest ``k`` from 2 up that is
    free. So a contestant that copies a name cannot take it from the one that owns it,
    wherever it is listed.
    """
    used = set(taken)
    out = list(names)
    for i in sorted(range(len(names)), key=lambda i: (claims[i], i)):
        name, k = names[i], 2
        while out[i] in used:
            out[i] = f"{name}~{k}"
            k += 1
        used.add(out[i])
    return out
