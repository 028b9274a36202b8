"""The README's promises: two set-up commands, and a leaderboard the CLI produced."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _readme() -> str:
    return (ROOT / "README.md").read_text()


def test_readme_gives_the_two_commands_and_ci_runs_the_test_one_verbatim():
    text = _readme()
    blocks = re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)
    assert blocks[0].strip() == "pip install . && fdi-bench run"
    assert blocks[1].strip() == 'pip install -e ".[test]" && pytest'
    ci = (ROOT / ".ci" / "run").read_text()
    assert blocks[1].strip() in ci.splitlines()


def test_readme_leaderboard_is_the_committed_cli_output():
    text = _readme()
    m = re.search(r"<!-- leaderboard:start -->\n(.*?)<!-- leaderboard:end -->", text, re.S)
    assert m, "leaderboard markers missing"
    md = (ROOT / "results" / "paper" / "leaderboard.md").read_text()
    title = next(ln for ln in md.splitlines() if ln.startswith("## Leaderboard at the false"))
    table = md.split(f"{title}\n\n", 1)[1].split("\n## ", 1)[0]
    assert m.group(1).strip() == table.strip()
    assert (ROOT / "results" / "paper" / "residuals_paper.png").exists()


def test_readme_findings_are_generated_from_the_committed_leaderboard():
    import json

    from fdi_bench.report.findings import baseline_findings

    text = _readme()
    m = re.search(r"<!-- findings:start -->\n(.*?)<!-- findings:end -->", text, re.S)
    assert m, "findings markers missing"
    data = json.loads((ROOT / "results" / "paper" / "leaderboard.json").read_text())
    generated = baseline_findings(data["leaderboard"])
    assert generated and m.group(1).strip() == generated.strip()
    md = (ROOT / "results" / "paper" / "leaderboard.md").read_text()
    section = md.split("## Baselines against the paper's schemes\n\n", 1)[1].split("\n## ", 1)[0]
    assert section.strip() == generated.strip()


def test_readme_encoders_paragraph_is_generated_from_the_committed_results():
    import json

    from fdi_bench.report.findings import target_findings

    m = re.search(r"<!-- encoders:start -->\n(.*?)<!-- encoders:end -->", _readme(), re.S)
    assert m, "encoders markers missing"
    data = json.loads((ROOT / "results" / "encoders-long" / "leaderboard.json").read_text())
    generated = target_findings(data["leaderboard"], data["targets"])
    assert generated and m.group(1).strip() == generated.strip()


def test_readme_discretization_paragraph_is_generated_from_the_committed_results():
    import json

    from fdi_bench.report.findings import discretization_findings

    pattern = r"<!-- discretization:start -->\n(.*?)<!-- discretization:end -->"
    m = re.search(pattern, _readme(), re.S)
    assert m, "discretization markers missing"
    data = json.loads((ROOT / "results" / "discretization" / "leaderboard.json").read_text())
    generated = discretization_findings(data["leaderboard"])
    assert generated and m.group(1).strip() == generated.strip()


def _md_section(title_start: str) -> tuple[str, str]:
    md = (ROOT / "results" / "paper" / "leaderboard.md").read_text()
    title = next(ln for ln in md.splitlines() if ln.startswith(f"## {title_start}"))[3:]
    return title, md.split(f"## {title}\n\n", 1)[1].split("\n## ", 1)[0].strip()


def test_readme_headline_and_notes_are_the_committed_report():
    text = _readme()
    m = re.search(r"<!-- headline:start -->\n(.*?)<!-- headline:end -->", text, re.S)
    assert m, "headline markers missing"
    title, body = _md_section("Headline at the false-alarm budget")
    assert m.group(1).strip() == f"### {title}\n\n{body}"
    assert "Rule: every row's level set for the suite's false-alarm budget" in body
    m = re.search(r"<!-- notes:start -->\n(.*?)<!-- notes:end -->", text, re.S)
    assert m, "notes markers missing"
    _, notes = _md_section("Notes on the results")
    assert m.group(1).strip() == notes and "`sm-uio`" in notes
