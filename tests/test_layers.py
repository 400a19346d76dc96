"""The packages' import layers (docs/architecture.md), checked over the source with `ast`:

- a package imports only packages of lower layers (and itself), so imports point one way;
- no import cycle between files;
- no function-local import of a psplat module: what a module needs is at its top, visible.
  The exceptions are lazy imports that keep `import psplat` light or optional, each listed in
  LAZY with its reason.
"""

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "psplat"

#: lowest first; a package may import packages of lower layers only (peers do not import each other)
LAYERS = [
    {"conf", "errors"},
    {"core"},
    {"data"},
    {"multiview"},
    {"mask_repair", "masks", "eval"},
    {"rasterizers"},
    {"bases"},
    {"losses"},
    {"heads"},
    {"model"},
    {"predict"},
    {"train"},
    {"tools"},
    {"cli"},
]
#: (importing module, imported module) -> why the import sits inside a function
LAZY = {
    ("psplat.rasterizers.numba_ewa", "psplat.rasterizers._numba_ewa_kernels"):
        "the kernels compile (or load their cache) on first use, not when psplat is imported",
    ("psplat.rasterizers.numba_ewa", "psplat.rasterizers._numba_project_kernels"):
        "the kernels compile (or load their cache) on first use, not when psplat is imported",
}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports():
    """-> [(module, imported psplat module, inside a function)] over every file of psplat/."""
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    out = []
    for mod, path in files.items():
        tree = ast.parse(path.read_text())
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        local = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(f)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            else:
                continue
            for name in names:
                if name.split(".")[0] != "psplat":
                    continue
                while name not in files and "." in name:
                    name = name.rpartition(".")[0]
                out.append((mod, name, id(node) in local))
    return out, files


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    if len(parts) < 2:
        return None  # psplat/__init__.py
    for i, layer in enumerate(LAYERS):
        if parts[1] in layer:
            return i
    raise AssertionError(f"{mod}: its package {parts[1]} is in no layer of tests/test_layers.py (add it)")


def test_imports_point_down_the_layers():
    imports, _ = _imports()
    wrong = []
    for src, dst, _ in imports:
        a, b = _layer(src), _layer(dst)
        if a is None or b is None or src.split(".")[1] == dst.split(".")[1]:
            continue
        if b >= a:
            wrong.append(f"{src} imports {dst} (layer {a} -> {b})")
    assert not wrong, "imports that point up or sideways:\n" + "\n".join(sorted(set(wrong)))


def test_no_import_cycle_between_files():
    imports, files = _imports()
    graph = defaultdict(set)
    for src, dst, _ in imports:
        if src != dst:
            graph[src].add(dst)
    state, stack, cycles = {}, [], []

    def visit(v):  # depth-first search; a grey node met again closes a cycle
        state[v] = "grey"
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == "grey":
                cycles.append(stack[stack.index(w):] + [w])
            elif w not in state:
                visit(w)
        stack.pop()
        state[v] = "black"

    for v in sorted(files):
        if v not in state:
            visit(v)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_function_local_import_of_a_psplat_module():
    imports, _ = _imports()
    local = sorted({(src, dst) for src, dst, is_local in imports if is_local and (src, dst) not in LAZY})
    assert not local, "function-local psplat imports (move them to the top, or list them in LAZY with a reason):\n" + \
        "\n".join(f"{s} -> {d}" for s, d in local)


def test_the_checker_sees_what_it_should():
    """The checker itself: it finds the imports it is meant to judge (not vacuous)."""
    imports, files = _imports()
    pairs = {(s, d) for s, d, _ in imports}
    assert ("psplat.train.job", "psplat.predict.pipeline") in pairs
    assert ("psplat.predict.pipeline", "psplat.eval.metrics") in pairs
    assert all(_layer(m) is not None for m in files if m != "psplat")
    assert set(LAZY) <= {(s, d) for s, d, is_local in imports if is_local}, "a LAZY entry no longer exists"
