"""The README's promises: two set-up commands, a short page, and a plug-in that works in
five minutes. Its generated blocks are checked in ``test_doc_blocks.py``, its links in
``test_doc_links.py``."""

import json
import re
import shlex
from pathlib import Path

import pytest

from fdi_bench.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _readme() -> str:
    return (ROOT / "README.md").read_text()


def _bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)


def test_readme_gives_the_two_commands_and_ci_runs_the_test_one_verbatim():
    blocks = _bash_blocks(_readme())
    assert blocks[0].strip() == "pip install . && fdi-bench run"
    assert blocks[1].strip() == 'pip install -e ".[test]" && pytest'
    ci = (ROOT / ".ci" / "run").read_text()
    assert blocks[1].strip() in ci.splitlines()


def test_readme_gives_the_development_tier_and_pytest_declares_its_marker():
    import tomllib

    assert 'pytest -m "not slow"' in _readme()
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
    options = options["ini_options"]
    assert any(m.startswith("slow:") for m in options["markers"])
    assert "--strict-markers" in options["addopts"]  # a misspelt marker is an error
    assert "-m" not in options["addopts"].split()  # plain pytest (CI) runs every tier


def test_readme_leads_in_at_most_250_lines():
    assert len(_readme().splitlines()) <= 250


@pytest.fixture
def plugin(tmp_path, monkeypatch) -> list[list[str]]:
    """The README's plug-in saved where it says, in a fresh folder; returns the commands
    that follow it (without ``fdi-bench``)."""
    text = _readme()
    marker = "<!-- example: hover_balance.py -->\n```python\n"
    assert marker in text
    code, after = text.split(marker, 1)[1].split("```", 1)
    assert "Save this as `my-detectors/hover_balance.py`" in text
    (tmp_path / "my-detectors").mkdir()
    (tmp_path / "my-detectors" / "hover_balance.py").write_text(code)
    monkeypatch.chdir(tmp_path)
    commands = _bash_blocks(after)[0].splitlines()
    assert all(c.startswith("fdi-bench ") for c in commands)
    return [shlex.split(c)[1:] for c in commands]


@pytest.mark.slow
def test_the_five_minute_plugin_passes_every_check_and_the_readme_ranks_it(plugin, capsys):
    check, run = plugin
    assert check[0] == "check" and main(check) == 0
    out = capsys.readouterr().out
    assert "hover-balance: 12 passed, 0 failed" in out
    assert run[0] == "run" and "hover-balance" in run[run.index("--detectors") + 1]
    # The README's command as given, on one seed, without figures.
    extra = ["--out", "out", "--seeds", "1", "--no-figures", "--no-progress", "--jobs", "2"]
    assert main([*run, *extra, "--format", "json"]) == 0
    board = json.loads(capsys.readouterr().out)
    runs = json.loads(Path("out/runs.json").read_text())
    mine = [r for r in runs if r["detector"] == "hover-balance"]
    assert mine and all(r["status"] == "ok" for r in mine)
    assert {r["detector"] for r in runs} >= {"hover-balance", "diff-residual", "kalman"}
    events = json.loads(Path("out/events.json").read_text())
    mine = [e for e in events if e["detector"] == "hover-balance"]
    assert mine and all(e["detected"] and e["isolated"] for e in mine), mine
    assert "hover-balance" in json.dumps(board)
