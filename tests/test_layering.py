"""The import graph follows the README's stage table: imports only point down, and no cycle exists.

Inside planner each row of the README's "What is inside" table is a stage whose modules may
import only the stages of the rows above it (and their own); the service imports planner, the
application planner and the service.

Every ``import`` and ``from ... import`` of the project's own packages is read with ``ast`` from
every module (at module level and inside functions alike, ``TYPE_CHECKING`` blocks included), so
a lazy import cannot hide an upward dependency or a cycle.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("planner", "service", "collocate")
README = ROOT / "README.md"


def readme_stages() -> list[tuple[str, list[str]]]:
    """``(step, [paths under planner/])`` of every row of the README's "What is inside" table that
    names planner paths, in the table's order (a path is ``errors.py`` or ``dynamics``)."""
    rows = []
    for line in README.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not line.startswith("|"):
            continue
        paths = re.findall(r"`planner/([\w.]+)/?`", cells[1])
        if paths:
            rows.append((cells[0], paths))
    return rows


def _module_prefix(path: str) -> str:
    """``errors.py`` -> ``planner.errors``; ``dynamics`` -> ``planner.dynamics``; ``__init__.py`` -> ``planner``."""
    stem = path[:-3] if path.endswith(".py") else path
    return "planner" if stem == "__init__" else f"planner.{stem}"


def stage_rules() -> dict[str, tuple[str, ...]]:
    """One rule per README row: the modules of a stage may import the stages above it and itself.
    Above planner: the service may import planner, the app planner and the service."""
    rules: dict[str, tuple[str, ...]] = {}
    seen: list[str] = []
    for _, paths in readme_stages():
        prefixes = [_module_prefix(p) for p in paths if p != "schemas"]  # schemas/ is data, not code
        seen += prefixes
        for prefix in prefixes:
            rules[prefix] = tuple(seen)
    rules["service"] = ("planner", "service")
    rules["collocate"] = ("planner", "service", "collocate")
    return rules


ALLOWED = stage_rules()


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
    matches = [prefix for prefix in ALLOWED if name == prefix or name.startswith(prefix + ".")]
    if not matches:
        raise AssertionError(f"{name} belongs to no stage of the README's table")
    return max(matches, key=len)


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


def test_ls_planner_is_the_readme_table():
    """Every entry of planner/ is named by one row of the README's table, and every name there exists."""
    listed = [p for _, paths in readme_stages() for p in paths]
    assert len(listed) == len(set(listed)), listed
    present = {p.name for p in (ROOT / "planner").iterdir() if p.name != "__pycache__" and not p.name.startswith(".")}
    assert set(listed) == present


def test_each_stage_of_planner_has_a_rule_in_table_order():
    order = [_module_prefix(p) for _, paths in readme_stages() for p in paths if p != "schemas"]
    assert order[:3] == ["planner.errors", "planner.registry", "planner.numeric"]
    assert [p for p in order if p in ("planner.dynamics", "planner.problem", "planner.nlp", "planner.verify",
                                      "planner.collocation", "planner.solve")] == [
        "planner.dynamics", "planner.problem", "planner.nlp", "planner.verify", "planner.collocation", "planner.solve"]
    modules = import_graph()
    assert all(_layer(m) for m in modules)  # no module outside a stage


def test_the_checker_sees_lazy_imports_upward_imports_and_cycles(tmp_path):
    """The checks above would fail on a planted violation: a function-level upward import, an upward
    import between two stages of planner, and a cycle."""
    graph = {"planner.verify.verdict": {"planner.collocation.refine", "service.client"},
             "planner.collocation.refine": {"planner.verify.verdict"},
             "planner.terms.costs": {"planner.nlp.graph", "planner.dynamics.models"},
             "service.client": set()}
    assert upward_imports(graph) == ["planner.terms.costs -> planner.nlp.graph",
                                     "planner.verify.verdict -> planner.collocation.refine",
                                     "planner.verify.verdict -> service.client"]
    assert cycles(graph) == [["planner.collocation.refine", "planner.verify.verdict"]]
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from service.client import PlannerClient\n    import planner.verify\n")
    known = {"service.client": src, "planner.verify": src, "planner.m": src}
    assert imports_of("planner.m", src, known) == {"service.client", "planner.verify"}


@pytest.mark.parametrize("prefix", [p for p in ALLOWED if p.startswith("planner.")])
def test_each_stage_imports_nothing_above_it(prefix):
    graph = import_graph()
    assert [m for m in graph if _within(m, prefix)], f"no module under {prefix}"
    assert [e for e in upward_imports(graph) if _within(e.split(" -> ")[0], prefix)] == []


# --- methods are asked, never named ---------------------------------------------------------------

def _method_name_branches(source: str, names: set[str]) -> list[int]:
    """Lines of ``source`` that compare with a method's name (``==``, ``!=``, ``in``, ``not in``
    against the name, or a tuple, list or set holding it) or test ``.startswith(name)``."""
    def named(node) -> bool:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return node.value in names
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return any(named(e) for e in node.elts)
        return False

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare) and any(named(c) for c in [node.left, *node.comparators]):
            lines.append(node.lineno)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr in ("startswith", "endswith") and any(named(a) for a in node.args)):
            lines.append(node.lineno)
    return lines


def test_nothing_branches_on_a_method_name():
    """Capabilities come from the method registry (:class:`planner.problem.methods.Method`): a
    comparison with a method's name anywhere in planner, service or the app fails here."""
    from planner.problem.methods import method_names
    names = set(method_names())
    found = [f"{path.relative_to(ROOT)}:{line}" for path in project_modules().values()
             for line in _method_name_branches(path.read_text(encoding="utf-8"), names)]
    assert found == []


def test_the_method_name_check_sees_each_kind_of_branch():
    names = {"collocation", "toppra"}
    src = ('if p.method == "collocation": pass\n'
           'if p.method not in ("collocation", "x"): pass\n'
           'if s.method.startswith("toppra"): pass\n'
           'if "collocation" != p.method: pass\n'
           'method = "collocation"\n'
           'x = get_method(p.method).transcribes\n')
    assert _method_name_branches(src, names) == [1, 2, 3, 4]


def test_no_test_imports_the_benchmarks():
    """Benchmarks may read the tests' reference solutions, never the other way round: a test's
    truth must not move when a benchmark is edited (and tests must run without bench/)."""
    offenders = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names if n == "bench" or n.startswith("bench.")]
    assert offenders == []
