"""The generated blocks of the README and of ``docs/``, made from the committed results.

A block is the text between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` in one page
of the repository. Each is made here from a committed results folder (``results/paper/``,
``results/encoders-long/``, ``results/discretization/``), so that no page can drift from
the numbers: ``tests/test_doc_blocks.py`` checks that every block equals what this module
makes, and after the results are regenerated ::

    python -m fdi_bench.report.doc_blocks          # rewrite every block in place
    python -m fdi_bench.report.doc_blocks --check  # list the stale ones (exit 1 if any)

rewrites them. Only the text between the markers changes; the markers stay where the pages
put them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fdi_bench.report.findings import (
    baseline_findings,
    discretization_findings,
    target_findings,
)
from fdi_bench.report.sections import plant_report

__all__ = ["BLOCKS", "Block", "HEADLINE_TOP_ROWS", "make", "read", "refresh", "stale"]

ROOT = Path(__file__).resolve().parents[2]
PAPER = Path("results") / "paper"
HEADLINE_TOP_ROWS = 5  # the headline's first rows in the README


@dataclass(frozen=True)
class Block:
    """A generated block: its page (relative to the repository), its marker name, and
    the function that makes its text from the repository's committed results."""

    page: str
    name: str
    source: str  # the committed file it is made from, for messages
    make: Callable[[Path], str]


def _md_section(root: Path, title_start: str) -> tuple[str, str]:
    """The ``## TITLE`` section of ``results/paper/leaderboard.md`` whose title begins so:
    (title, body), the body up to the next ``## `` heading."""
    md = (root / PAPER / "leaderboard.md").read_text()
    title = next(ln for ln in md.splitlines() if ln.startswith(f"## {title_start}"))[3:]
    return title, md.split(f"## {title}\n\n", 1)[1].split("\n## ", 1)[0].strip()


def _headline(root: Path) -> str:
    title, body = _md_section(root, "Headline at the false-alarm budget")
    return f"### {title}\n\n{body}"


def _headline_top(root: Path) -> str:
    """The headline's title, header and first ranked rows (the README's view of it)."""
    title, body = _md_section(root, "Headline at the false-alarm budget")
    lines = body.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| rank |"))
    table = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        table.append(ln)
    header, rows = table[:2], table[2:]
    ranked = [r for r in rows if r.split("|")[1].strip().isdigit()]
    top = ranked[:HEADLINE_TOP_ROWS]
    lead = f"**{title}**: the first {len(top)} of {len(ranked)} ranked rows"
    return lead + "\n\n" + "\n".join([*header, *top])


def _notes(root: Path) -> str:
    return _md_section(root, "Notes on the results")[1]


def _leaderboard(root: Path) -> str:
    return _md_section(root, "Leaderboard at the false")[1]


def _leaderboard_json(root: Path, folder: str) -> dict:
    return json.loads((root / "results" / folder / "leaderboard.json").read_text())


def _findings(root: Path) -> str:
    data = _leaderboard_json(root, "paper")
    return baseline_findings(data["leaderboard"], plant_report(data.get("meta")).schemes)


def _findings_lead(root: Path) -> str:
    """The findings' first paragraph, without the sentence that leads into the list of
    groups (the README's view of them)."""
    lead = _findings(root).strip().split("\n\n", 1)[0]
    if lead.endswith(":") and ". " in lead:
        lead = lead[: lead.rindex(". ") + 1]
    return lead


def _encoders(root: Path) -> str:
    data = _leaderboard_json(root, "encoders-long")
    schemes = plant_report(data.get("meta")).schemes
    return target_findings(data["leaderboard"], data["targets"], schemes)


def _discretization(root: Path) -> str:
    return discretization_findings(_leaderboard_json(root, "discretization")["leaderboard"])


_LEADERBOARD_MD = "results/paper/leaderboard.md"
BLOCKS: tuple[Block, ...] = (
    Block("README.md", "headline-top", _LEADERBOARD_MD, _headline_top),
    Block("README.md", "findings-lead", "results/paper/leaderboard.json", _findings_lead),
    Block("docs/results.md", "headline", _LEADERBOARD_MD, _headline),
    Block("docs/results.md", "notes", _LEADERBOARD_MD, _notes),
    Block("docs/results.md", "leaderboard", _LEADERBOARD_MD, _leaderboard),
    Block("docs/results.md", "findings", "results/paper/leaderboard.json", _findings),
    Block("docs/evaluators.md", "encoders", "results/encoders-long/leaderboard.json", _encoders),
    Block(
        "docs/scenarios.md",
        "discretization",
        "results/discretization/leaderboard.json",
        _discretization,
    ),
)


def _pattern(name: str) -> re.Pattern[str]:
    n = re.escape(name)
    return re.compile(rf"(<!-- {n}:start -->\n)(.*?)(<!-- {n}:end -->)", re.S)


def read(block: Block, root: Path = ROOT) -> str:
    """The block's text as its page holds it (stripped); KeyError without its markers."""
    text = (root / block.page).read_text()
    found = _pattern(block.name).findall(text)
    if len(found) != 1:
        raise KeyError(f"{block.page}: {len(found)} '{block.name}' blocks (need one)")
    return found[0][1].strip()


def make(block: Block, root: Path = ROOT) -> str:
    """The block's text made from the committed results (stripped)."""
    return block.make(root).strip()


def stale(root: Path = ROOT) -> list[Block]:
    """The blocks whose page does not hold what the committed results make."""
    return [b for b in BLOCKS if read(b, root) != make(b, root)]


def refresh(root: Path = ROOT) -> list[Block]:
    """Rewrite every stale block in its page; returns those rewritten."""
    changed = stale(root)
    for page in dict.fromkeys(b.page for b in changed):
        path = root / page
        text = path.read_text()
        for b in changed:
            if b.page == page:
                body = make(b, root)
                text = _pattern(b.name).sub(lambda m, s=body: m[1] + s + "\n" + m[3], text)
        path.write_text(text)
    return changed


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fdi_bench.report.doc_blocks",
        description="rewrite the README's and docs/' generated blocks from the committed "
        "results (--check: only list the stale ones)",
    )
    p.add_argument("--check", action="store_true", help="list stale blocks, exit 1 if any")
    p.add_argument("--root", type=Path, default=ROOT, help="the repository (default: this)")
    args = p.parse_args(argv)
    todo = stale(args.root) if args.check else refresh(args.root)
    for b in todo:
        verb = "stale" if args.check else "rewrote"
        print(f"{verb}: {b.page} <!-- {b.name} --> from {b.source}")
    return 1 if args.check and todo else 0


if __name__ == "__main__":
    sys.exit(main())
