"""The package's layering (docs/architecture.md): every module imports only from layers above it."""

from __future__ import annotations

import ast
from pathlib import Path

import isci

LAYER = {
    "errors": 0, "scenario": 0, "io": 0,
    "lambertian": 1, "channel": 1, "photometry": 1, "noise": 1,
    "geometry": 2, "metrics": 2,
    "system": 3,
    "sensing": 4, "optimize": 4,
    "trajectory": 5, "control": 5, "simulate": 5,
    "report": 6, "figures": 6, "reproduce": 6, "fit_layout": 6,
    "sweep": 7,
    "cli": 8,
}
ROOT = Path(isci.__file__).resolve().parent


def _imports(path: Path):
    pkg = path.relative_to(ROOT.parent).with_suffix("").parts
    if path.name == "__init__.py":
        pkg = pkg[:-1] + ("__init__",)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = list(pkg[:-node.level])
            target = base + (node.module.split(".") if node.module else [])
            if len(target) >= 2:
                yield target[1], [a.name for a in node.names]
            else:  # "from . import x"
                for a in node.names:
                    yield a.name, []
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("isci."):
            yield node.module.split(".")[1], []


def test_every_module_imports_only_downward():
    bad = []
    for path in ROOT.rglob("*.py"):
        top = path.relative_to(ROOT).with_suffix("").parts[0]
        if top not in LAYER:
            assert top in ("__init__", "__main__"), f"{path}: module not placed in a layer"
            continue
        for target, _ in _imports(path):
            if target in LAYER and LAYER[target] > LAYER[top]:
                bad.append(f"{path.relative_to(ROOT)} imports isci.{target}")
    assert not bad, bad
