"""The package's layers import one way: each module imports only modules of its own layer
or of the layers below it (at module level or inside a function alike), and no modules
import each other in a circle. The layers, from the ground up, are listed here."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# From the ground up; a folder's entry (ending in /) takes every module under it that no
# file entry names. A module imports only from its own layer and those listed before it.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("fdi_bench/version.py", "fdi_bench/numerics.py",
              "fdi_bench/resources.py", "fdi_bench/validation.py", "fdi_bench/interrupts.py",
              "fdi_bench/storage.py", "fdi_bench/hashing.py", "fdi_bench/tomlfile.py",
              "fdi_bench/parameters.py", "fdi_bench/processes.py")),
    ("sim", ("fdi_bench/sim/", "fdi_bench/plants/")),
    ("detect", ("fdi_bench/detect/", "detectors/")),
    ("evaluate", ("fdi_bench/evaluate/", "evaluators/")),
    ("contestants' sandbox", ("fdi_bench/sandbox/",)),
    ("score", ("fdi_bench/score/",)),
    ("execution and store", ("fdi_bench/scale/",)),
    ("run", ("fdi_bench/bench/",)),
    ("report", ("fdi_bench/report/", "fdi_bench/plants/helicopter/report.py")),
    # The package's face: its public API names every layer (loaded on first use).
    ("cli and the public API", ("fdi_bench/cli.py", "fdi_bench/cli_args.py",
                                "fdi_bench/cli_detect.py", "fdi_bench/cli_run.py",
                                "fdi_bench/__main__.py",
                                "fdi_bench/__init__.py")),
]  # fmt: skip


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for the package and the built-in contestants."""
    out = {}
    for top in ("fdi_bench", "detectors", "evaluators"):
        for path in (ROOT / top).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


def _layer(path: Path) -> int:
    rel = path.relative_to(ROOT).as_posix()
    for i, (_, entries) in enumerate(LAYERS):
        if rel in entries:
            return i
    best = None
    for i, (_, entries) in enumerate(LAYERS):
        for e in entries:
            if e.endswith("/") and rel.startswith(e) and (best is None or len(e) > best[1]):
                best = (i, len(e))
    assert best is not None, f"{rel} is in no layer: add it to LAYERS"
    return best[0]


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules ``path`` imports, anywhere in it (``from a import b`` is the
    module ``a.b`` where that is one, else ``a``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                if sub in modules:
                    found.add(sub)
                elif node.module in modules:
                    found.add(node.module)
    return found


def _graph() -> tuple[dict[str, Path], dict[str, set[str]]]:
    modules = _modules()
    name_of = {p: m for m, p in modules.items()}
    graph = {m: _imports(p, modules) - {m} for m, p in modules.items()}
    return {name_of[p]: p for p in name_of}, graph


def test_every_import_runs_down_the_layers_or_stays_in_its_own():
    modules, graph = _graph()
    up = []
    for mod, targets in sorted(graph.items()):
        for t in sorted(targets):
            a, b = _layer(modules[mod]), _layer(modules[t])
            if b > a:
                up.append(f"{mod} ({LAYERS[a][0]}) imports {t} ({LAYERS[b][0]})")
    assert not up, "imports that run back up:\n" + "\n".join(up)


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_modules_import_each_other_in_a_circle():
    _, graph = _graph()
    assert _circles(graph) == []


def test_the_checks_find_an_upward_import_and_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    modules = _modules()
    assert _layer(modules["fdi_bench.report.html"]) > _layer(modules["fdi_bench.sim.plant"])
    assert "fdi_bench.report.html" in _imports(modules["fdi_bench.cli"], modules) or any(
        "fdi_bench.report" in t for t in _imports(modules["fdi_bench.cli"], modules)
    )
