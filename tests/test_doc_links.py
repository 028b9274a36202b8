"""Every relative link of the README, ARCHITECTURE.md and docs/ resolves: to a file or
folder of the repository and, with ``#anchor``, to a heading of that page (GitHub's slug)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted([ROOT / "README.md", ROOT / "ARCHITECTURE.md", *(ROOT / "docs").glob("*.md")])

LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)  # https:, mailto:, ...


def _prose(text: str) -> list[str]:
    """The page's lines outside fenced code blocks, code spans blanked (a link there is
    text, not a link)."""
    lines, fence = [], None
    for line in text.splitlines():
        m = re.match(r"\s*(`{3,}|~{3,})", line)
        if m and (fence is None or m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence)):
            fence = m.group(1) if fence is None else None
            continue
        if fence is None:
            lines.append(re.sub(r"(`+)(.+?)\1", "code", line))
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation but ``-``
    and ``_`` removed, spaces as ``-``."""
    text = re.sub(r"(`+)(.+?)\1", r"\2", heading)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """Every heading's anchor on a Markdown page (a repeated one gets ``-1``, ``-2``...)."""
    seen: dict[str, int] = {}
    out = set()
    text = page.read_text()
    fence = None
    for line in text.splitlines():
        m = re.match(r"\s*(`{3,}|~{3,})", line)
        if m and (fence is None or m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence)):
            fence = m.group(1) if fence is None else None
            continue
        h = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if fence is None and h:
            base = slug(h.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(page: Path) -> list[str]:
    return [m.group(1) for line in _prose(page.read_text()) for m in LINK.finditer(line)]


def test_the_slug_is_githubs():
    assert slug("Large sweeps: all cores, a Dask cluster, resumable results") == (
        "large-sweeps-all-cores-a-dask-cluster-resumable-results"
    )
    assert slug("A worked example: `svf-residual`") == "a-worked-example-svf-residual"
    assert slug("The baselines and evaluators against the paper's schemes") == (
        "the-baselines-and-evaluators-against-the-papers-schemes"
    )
    assert slug("Metrics, the ranking rule and the results files") == (
        "metrics-the-ranking-rule-and-the-results-files"
    )


def test_links_in_code_are_not_links_and_images_are(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("see [a](a.md) and `[b](b.md)`\n```\n[c](c.md)\n```\n![d](d.png)\n")
    assert links(page) == ["a.md", "d.png"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = []
    for target in links(page):
        if EXTERNAL.match(target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif ROOT not in dest.parents and dest != ROOT:
            broken.append(f"{target}: outside the repository")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading '{anchor}' in {dest.relative_to(ROOT)}")
        elif anchor and dest.suffix != ".md" and f'id="{anchor}"' not in dest.read_text():
            broken.append(f"{target}: no id '{anchor}' in {dest.relative_to(ROOT)}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_every_docs_page_is_in_the_index_and_the_readme_leads_into_docs():
    index = {t.partition("#")[0] for t in links(ROOT / "docs" / "README.md")}
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"README.md"}
    assert pages <= index, f"not in docs/README.md: {sorted(pages - index)}"
    readme = {t.partition("#")[0] for t in links(ROOT / "README.md")}
    assert {f"docs/{p}" for p in pages} <= readme
