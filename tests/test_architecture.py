"""The import structure of the packages: no import cycle anywhere, counting imports inside
functions (a cycle hidden by a function-level import is still a cycle: its modules cannot be
read, tested or split apart one at a time), and acting on a policy never imports training."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("drake_mm", "optimization", "rl")


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that importing ``name`` may import: every ``import`` and
    ``from ... import`` in the file, at any depth, with the packages above each target (their
    ``__init__`` runs first)."""
    is_pkg = path.name == "__init__.py"
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + is_pkg]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            targets.add(mod)
            targets.update(f"{mod}.{a.name}" for a in node.names)  # submodules imported by name
    edges = set()
    for t in targets:
        parts = t.split(".")
        for k in range(1, len(parts) + 1):
            m = ".".join(parts[:k])
            if m in modules and m != name and not name.startswith(m + "."):
                edges.add(m)
    return edges


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def test_the_cycle_finder_finds_a_cycle_through_a_function_level_import(tmp_path):
    """The check itself can fail: a hidden cycle (a -> b at the top, b -> a in a function)."""
    (tmp_path / "a.py").write_text("import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from a import g\n")
    modules = {"a": tmp_path / "a.py", "b": tmp_path / "b.py"}
    graph = {n: _imports(n, p, modules) for n, p in modules.items()}
    assert _cycles(graph) == [["a", "b"]]


def test_no_import_cycle_in_any_package():
    graph = _graph()
    assert len(graph) > 50 and "rl.learn.pipeline" in graph
    assert _cycles(graph) == []


def test_the_foundation_imports_no_upper_package():
    graph = _graph()
    for name, deps in graph.items():
        if name.startswith("drake_mm"):
            upper = sorted(d for d in deps if not d.startswith("drake_mm"))
            assert not upper, f"{name} imports {upper}"


def test_acting_on_a_policy_never_imports_training():
    graph = _graph()
    for acting in ("rl.policy", "rl.policy_io", "rl.hrl_cl", "rl.methods", "rl.envs"):
        training = sorted(m for m in _reachable(graph, acting) if m.startswith("rl.learn"))
        assert not training, f"{acting} reaches {training}"
