"""The house rules of the layout: no import cycle among trackfuse's modules, no arrow from the
library up to the experiments, and io/ and fill/ know no tracker, pipeline or runner."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {
    "trackfuse": "trackfuse",
    "detectors": "trackfuse.detectors",
    "association": "trackfuse.association",
    "predictor": "trackfuse.predictor",
}


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, pkg in FOLDERS.items():
        for f in (REPO / folder).rglob("*.py"):
            parts = [
                p for p in f.relative_to(REPO / folder).with_suffix("").parts if p != "__init__"
            ]
            mods[".".join([pkg, *parts])] = f
    return mods


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the trackfuse modules it imports (at any depth of its code)."""
    out: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("trackfuse"):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    out[m].add(sub if sub in mods else node.module)
            elif isinstance(node, ast.Import):
                out[m].update(a.name for a in node.names if a.name.startswith("trackfuse"))
    return {m: {e for e in es if e in mods and e != m} for m, es in out.items()}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle() -> None:
    edges = _edges(_modules())
    edges = {
        m: {e for e in es if not (m.startswith(e + ".") or e == "trackfuse")}
        for m, es in edges.items()
    }
    assert _cycles(edges) == []


def test_no_arrow_up_to_experiments_and_io_fill_know_no_tracker() -> None:
    edges = _edges(_modules())
    for m, es in edges.items():
        if not m.startswith(("trackfuse.experiments", "trackfuse.commands")):
            assert not any(e.startswith("trackfuse.experiments") for e in es), (m, es)
        if m.startswith(("trackfuse.io", "trackfuse.fill")):
            assert not es & {"trackfuse.tracker", "trackfuse.pipeline", "trackfuse.run"}, (m, es)
