"""Text from the records written so that each format reads it back as text."""

import csv
import io
import re

import pandas as pd

from fdi_bench.report.escape import csv_text, md_code, md_text, plain

HOSTILE = ["a|b<b>x</b>[l](http://x)", "``tick`` `", "\\|", "_em_ *st* ~~s~~ $x$ &lt;", "www.x.io"]


def test_markdown_text_renders_as_itself_with_every_pipe_escaped():
    for s in HOSTILE:
        got = md_text(s)
        # CommonMark drops a backslash before ASCII punctuation: what renders is s.
        assert re.sub(r"\\([!-/:-@\[-`{-~])", r"\1", got) == s
        assert not _bare_pipes(got), got


def _bare_pipes(text: str) -> int:
    """Pipes that end a GFM table cell: those no backslash escapes."""
    n, i = 0, 0
    while i < len(text):
        if text[i] == "\\":
            i += 2
            continue
        n += text[i] == "|"
        i += 1
    return n


def test_ordinary_names_and_intervals_are_written_unchanged():
    for s in ("sm-uio[mu_F=0.2] + cusum", "0.80 [0.49, 0.94]", "sweep: fault size"):
        assert md_text(s) == s


def test_a_code_span_is_closed_by_no_backtick_of_its_text():
    for s in HOSTILE:
        span = md_code(s)
        fence = re.match("`+", span).group(0)
        inner = span[len(fence) : -len(fence)]
        # CommonMark: the span ends at the first backtick run as long as the fence, and
        # one space is stripped from each end when both ends have one.
        assert not re.search(f"(?<!`){fence}(?!`)", inner), span
        if inner.startswith(" ") and inner.endswith(" ") and inner.strip():
            inner = inner[1:-1]
        assert inner == s


def test_control_characters_are_written_as_their_escapes():
    assert plain("a\nb\x1b[2J\u2028") == "a\\nb\\x1b[2J\\u2028"
    assert md_text("x\ny") == "x\\\\ny"  # renders as x\ny, on one line


def test_a_carriage_return_in_a_text_cell_does_not_end_the_csv_row():
    df = pd.DataFrame({"detector": ["x"], "reason": ['a\rb, "c"\nd'], "n": [1]})
    rows = list(csv.reader(io.StringIO(csv_text(df), newline="")))
    assert rows == [["detector", "reason", "n"], ["x", 'a\\rb, "c"\nd', "1"]]
