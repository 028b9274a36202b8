"""Text from the records as each table format must write it, so that it stays text.

Row names, group labels and reasons reach the tables from outside the harness (a
contestant's reported name, an exception it raised, a suite's labels). The harness refuses
names with control characters (:mod:`fdi_bench.sandbox.names`), but a reason may hold
anything, and a Markdown cell holding ``|`` would shift the row's columns, ``<b>`` or
``[l](http://x)`` would become markup. HTML is escaped by Jinja2 and pandas; these are the
other formats.
"""

from __future__ import annotations

import re

import pandas as pd

__all__ = ["plain", "md_text", "md_code", "csv_text"]

# Backslash-escaped in Markdown text, where they could start markup inside a line: code,
# emphasis and strikethrough, HTML and autolinks, a table cell's end, an entity, GitHub's
# inline math; "_" unless inside a word (mu_F, where it cannot emphasize); "](" (the
# only link a line can make: the document defines no reference); and the ":" of "://"
# and "." of "www." (GitHub links a bare address).
_MD_SPECIAL = re.compile(
    r"[\\`*<>|&$~]|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])|\](?=\()|(?i:(?<=[a-z0-9]):(?=//)|(?<=www)\.)"
)


def plain(text: object) -> str:
    """``text`` with each non-printable character (newline, escape, ...) written as its
    Python escape (``\\n``, ``\\x1b``): one line, with nothing a terminal acts on."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


def md_text(text: object) -> str:
    """``text`` as Markdown text that renders as itself, on one line: a table cell, a list
    item's words, inside ``*emphasis*``."""
    return _MD_SPECIAL.sub(lambda m: "\\" + m.group(0), plain(text))


def md_code(text: object) -> str:
    """``text`` as a Markdown code span (not for a table cell, where a ``|`` would still
    end the cell): fenced by more backticks than it holds in a row, so none closes it."""
    s = plain(text)
    fence = "`" * (1 + max((len(r) for r in re.findall("`+", s)), default=0))
    pad = " " if s.startswith("`") or s.endswith("`") or (s[:1] == s[-1:] == " ") else ""
    return f"{fence}{pad}{s}{pad}{fence}"


def csv_text(df: pd.DataFrame) -> str:
    """``df.to_csv(index=False)``, each carriage return in a text cell written ``\\r``: the
    csv module quotes a field with a newline, not one with a bare carriage return, which
    ends the row for every reader."""
    text = df.select_dtypes(include=["object", "string"]).columns
    fixed = {c: df[c].map(lambda v: v.replace("\r", "\\r") if isinstance(v, str) else v)
             for c in text}  # fmt: skip
    return df.assign(**fixed).to_csv(index=False) if fixed else df.to_csv(index=False)
