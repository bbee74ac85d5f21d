"""The package's layering (docs/architecture.md): every module imports only from layers above
it, and no two modules import each other (directly or through a chain), lazily or not."""

from __future__ import annotations

import ast
from pathlib import Path

import isci

#: top-level module or subpackage of isci -> layer; a module may import only equal or lower layers
LAYER = {
    "errors": 0, "scenario": 0, "io": 0, "resources": 0, "inputs": 0, "progress": 0,
    "physics": 1,
    "geometry": 2, "metrics": 2,
    "system": 3,
    "sensing": 4, "optimize": 4,
    "faults": 4,
    "control": 5, "building": 5,
    "reporting": 6,
    "sweep": 7, "live": 7,
    "cli": 8,
}
ROOT = Path(isci.__file__).resolve().parent


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module(p): p for p in ROOT.rglob("*.py")}


def _imports(path: Path, known: dict[str, Path]):
    """Absolute names of the isci modules that ``path`` imports (anywhere in the file)."""
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level > 0:
                base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.startswith("isci"):
                target = node.module
            else:
                continue
            for a in node.names:  # "from pkg import submodule" imports the submodule
                sub = f"{target}.{a.name}"
                yield sub if sub in known else target
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("isci."):
                    yield a.name


def _top(mod: str) -> str:
    return mod.split(".")[1] if "." in mod else ""


def test_every_module_is_placed_in_a_layer():
    for mod in _modules():
        assert _top(mod) in LAYER or _top(mod) in ("", "__main__"), f"{mod}: not placed in a layer"


def test_every_module_imports_only_downward():
    known = _modules()
    bad = []
    for mod, path in known.items():
        top = _top(mod)
        if top not in LAYER:
            continue
        for target in _imports(path, known):
            t = _top(target)
            if t in LAYER and LAYER[t] > LAYER[top]:
                bad.append(f"{mod} imports {target}")
    assert not bad, bad


def test_no_import_cycles():
    known = _modules()
    graph = {m: {t for t in _imports(p, known) if t in known and t != m} for m, p in known.items()}
    # a package's __init__ re-exporting its submodules is not a cycle with them
    for m in graph:
        graph[m] = {t for t in graph[m] if not m.startswith(t + ".")}
    # Tarjan's strongly connected components
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                sccs.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not sccs, f"import cycles: {sccs}"


def test_sweep_spec_knows_every_pipeline():
    from isci.sweep.pipeline import PIPELINES
    from isci.sweep.spec import PIPELINE_NAMES

    assert tuple(PIPELINES) == PIPELINE_NAMES
