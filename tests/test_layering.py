"""The import graph follows DESIGN.md's layers: imports only point down, and no cycle exists.

Every ``import`` and ``from ... import`` of the project's own packages is read with ``ast`` from
every module (at module level and inside functions alike, ``TYPE_CHECKING`` blocks included), so
a lazy import cannot hide an upward dependency or a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("planner", "service", "collocate")
# what each layer may import, by module prefix (a prefix matches itself and its submodules)
ALLOWED = {
    "planner.dynamics": ("planner.dynamics", "planner.errors", "planner.numeric"),
    "planner.transcription": ("planner.transcription", "planner.errors", "planner.numeric"),
    "planner": ("planner",),
    "service": ("planner", "service"),
    "collocate": ("planner", "service", "collocate"),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    """Module name -> file, for every module of the project's packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")) if (ROOT / pkg).is_dir() else []:
            out[_module_name(path)] = path
    return out


def _resolve(node: ast.ImportFrom, current: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = current.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules that module ``name`` imports anywhere in its source."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()

    def add(target: str) -> None:
        while target and target not in known:  # `import planner.x.y` names planner.x.y
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES:
                    add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(node, name, path.name == "__init__.py")
            if module.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:  # `from planner import solve` may name a submodule
                sub = f"{module}.{alias.name}"
                add(sub if sub in known else module)
    return found


def import_graph() -> dict[str, set[str]]:
    known = project_modules()
    return {name: imports_of(name, path, known) for name, path in known.items()}


def _layer(name: str) -> str:
    return max((prefix for prefix in ALLOWED if name == prefix or name.startswith(prefix + ".")), key=len)


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import that leaves its layer's allowed set, as ``importer -> imported``."""
    bad = []
    for name, targets in sorted(graph.items()):
        allowed = ALLOWED[_layer(name)]
        bad += [f"{name} -> {t}" for t in sorted(targets) if not any(_within(t, a) for a in allowed)]
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_imports_only_point_down_the_layers():
    assert upward_imports(import_graph()) == []


def test_the_project_has_no_import_cycle():
    assert cycles(import_graph()) == []


def test_the_checker_sees_lazy_imports_upward_imports_and_cycles(tmp_path):
    """The checks above would fail on a planted violation: a function-level upward import and a cycle."""
    graph = {"planner.verify": {"planner.collocation", "service.client"}, "planner.collocation": {"planner.verify"},
             "service.client": set()}
    assert upward_imports(graph) == ["planner.verify -> service.client"]
    assert cycles(graph) == [["planner.collocation", "planner.verify"]]
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from service.client import PlannerClient\n    import planner.verify\n")
    known = {"service.client": src, "planner.verify": src, "planner.m": src}
    assert imports_of("planner.m", src, known) == {"service.client", "planner.verify"}


@pytest.mark.parametrize("prefix", ["planner.dynamics", "planner.transcription"])
def test_the_lowest_layers_import_nothing_above_them(prefix):
    graph = import_graph()
    assert [m for m in graph if _within(m, prefix)], f"no module under {prefix}"
    assert [e for e in upward_imports(graph) if _within(e.split(" -> ")[0], prefix)] == []
