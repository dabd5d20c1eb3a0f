"""The house's rules, read from the source (no import of the package): the layers, no import circle, sizes.

The layers (docs/DESIGN.md, "As built"), lowest first. A module may import its own package and the
packages of lower layers, never a higher layer; no module imports the root package (``robosuite_peg``,
the face: its set-up is ``robosuite_peg._setup``, which every ``robosuite_peg.*`` import runs first).
Function-level imports count: a lazy import is still a dependency.
"""

import ast
import collections
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "robosuite_peg"

LAYERS = (
    ("_version", "_gl", "logging_utils", "sensors", "overrides", "video", "registry"),  # foundations
    ("engine",),                                                               # local / Ray executors
    ("_setup", "models"),                                                      # set-up; MJCF models and pure geometry
    ("controllers",),                                                          # the admittance controller
    ("environments", "policies", "data"),                                      # the task; scripted policies; datasets
    ("exploration", "fusion"),                                                 # the collector; the fusion network
    ("wrappers", "export"),                                                    # the fused observation; dataset exports
    ("rl",),                                                                   # SAC, evaluation, report
    ("pipeline",),                                                             # collect -> fusion -> SAC -> report
    ("study",),                                                                # seeds x states x conditions
    ("cli",),                                                                  # robosuite-peg
    ("__main__",),                                                             # python -m robosuite_peg
    ("",),                                                                     # the root: the package's face
)
LAYER = {pkg: i for i, names in enumerate(LAYERS) for pkg in names}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(name: str) -> set[str]:
    """The package's modules that ``name`` imports (anywhere in its body)."""
    path = MODULES[name]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else []))
            # `from pkg import sub` depends on pkg.sub when sub is a module, else on pkg.
            found |= {f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names}
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name) for name in MODULES}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_has_a_layer():
    assert {_package(m) for m in MODULES} <= set(LAYER), "a new top-level module or package needs a layer in LAYERS"


def test_no_import_runs_up_a_layer():
    bad = [f"{a} -> {b}" for a, targets in GRAPH.items() for b in targets
           if _package(a) != _package(b) and LAYER[_package(b)] >= LAYER[_package(a)]]
    assert not bad, "imports from a layer to a higher or same one: " + ", ".join(sorted(bad))


def test_nothing_imports_the_root_package():
    assert not [a for a, targets in GRAPH.items() if "robosuite_peg" in targets and a != "robosuite_peg"]


def test_no_import_circle():
    # Tarjan's strongly connected components on the module graph.
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in MODULES:
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


def test_the_checks_see_a_violation():
    # The graph reader finds the edges it must (else the rules above would pass on an empty graph).
    assert "robosuite_peg.models.shapes" in GRAPH["robosuite_peg.models.objects"]
    assert "robosuite_peg.fusion.checkpoint" in GRAPH["robosuite_peg.wrappers.fusion"]
    assert sum(len(t) for t in GRAPH.values()) > 150


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_and_function_sizes(name):
    source = MODULES[name].read_text()
    assert len(source.splitlines()) <= MAX_MODULE_LINES, f"{name}: {len(source.splitlines())} lines"
    long = collections.Counter()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                long[node.name] = n
    assert not long, f"{name}: functions over {MAX_FUNCTION_LINES} lines: {dict(long)}"
