"""The generated blocks of the README and docs/ are what the committed results make
(``fdi_bench.report.doc_blocks``), and agree with the committed leaderboard.md."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from fdi_bench.report import doc_blocks
from fdi_bench.report.doc_blocks import BLOCKS, make, read

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "results" / "paper"


def _block(page: str, name: str) -> str:
    return read(next(b for b in BLOCKS if (b.page, b.name) == (page, name)), ROOT)


def _md_section(title_start: str) -> tuple[str, str]:
    md = (PAPER / "leaderboard.md").read_text()
    title = next(ln for ln in md.splitlines() if ln.startswith(f"## {title_start}"))[3:]
    return title, md.split(f"## {title}\n\n", 1)[1].split("\n## ", 1)[0].strip()


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: f"{b.page}:{b.name}")
def test_each_block_is_what_the_committed_results_make(block):
    assert make(block, ROOT), f"{block.name} made nothing"
    assert read(block, ROOT) == make(block, ROOT), (
        f"{block.page} <!-- {block.name} --> is stale: python -m fdi_bench.report.doc_blocks"
    )


def test_no_page_holds_a_block_the_generator_does_not_know():
    known = {(b.page, b.name) for b in BLOCKS}
    pages = [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    for page in pages:
        rel = str(page.relative_to(ROOT))
        for name in re.findall(r"<!-- ([\w-]+):start -->", page.read_text()):
            assert (rel, name) in known, f"{rel}: block {name} has no generator"


def test_the_headline_notes_and_leaderboard_are_the_committed_report():
    title, body = _md_section("Headline at the false-alarm budget")
    assert _block("docs/results.md", "headline") == f"### {title}\n\n{body}"
    assert "Rule: every row's level set for the suite's false-alarm budget" in body
    _, notes = _md_section("Notes on the results")
    assert _block("docs/results.md", "notes") == notes and "`sm-uio`" in notes
    _, table = _md_section("Leaderboard at the false")
    assert _block("docs/results.md", "leaderboard") == table
    assert (PAPER / "residuals_paper.png").exists()


def test_the_readme_headline_is_the_first_rows_of_the_full_one():
    top = _block("README.md", "headline-top").splitlines()
    full = _block("docs/results.md", "headline").splitlines()
    title = full[0].removeprefix("### ")
    assert top[0].startswith(f"**{title}**: the first 5 of 18 ranked rows")
    table = top[2:]
    assert len(table) == 2 + 5
    start = full.index(table[0])
    assert full[start : start + len(table)] == table
    assert [r.split("|")[1].strip() for r in table[2:]] == ["1", "2", "3", "4", "5"]


def test_the_findings_are_generated_from_the_committed_leaderboard():
    from fdi_bench.report.findings import baseline_findings

    data = json.loads((PAPER / "leaderboard.json").read_text())
    generated = baseline_findings(data["leaderboard"]).strip()
    assert generated and _block("docs/results.md", "findings") == generated
    assert _md_section("Baselines against the paper's schemes")[1] == generated
    lead = _block("README.md", "findings-lead")
    assert generated.startswith(lead) and lead.endswith(".") and "9 of 9 groups" in lead


def test_refresh_rewrites_emptied_blocks_and_check_reports_them(tmp_path, capsys):
    for rel in ["README.md", *(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))]:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    shutil.copytree(ROOT / "results" / "paper", tmp_path / "results" / "paper",
                    ignore=shutil.ignore_patterns("*.png", "*.html", "*.csv"))  # fmt: skip
    for folder in ("encoders-long", "discretization"):
        (tmp_path / "results" / folder).mkdir(parents=True)
        shutil.copy(ROOT / "results" / folder / "leaderboard.json", tmp_path / "results" / folder)
    page = tmp_path / "docs" / "results.md"
    original = page.read_text()
    emptied = re.sub(r"(<!-- notes:start -->\n).*?(<!-- notes:end -->)", r"\1\2", original,
                     flags=re.S)  # fmt: skip
    assert emptied != original
    page.write_text(emptied)
    assert doc_blocks.main(["--check", "--root", str(tmp_path)]) == 1
    assert "stale: docs/results.md <!-- notes -->" in capsys.readouterr().out
    assert page.read_text() == emptied  # --check writes nothing
    assert doc_blocks.main(["--root", str(tmp_path)]) == 0
    assert page.read_text() == original
    assert doc_blocks.main(["--check", "--root", str(tmp_path)]) == 0
