"""The house's layout: which room may import what, and that every name used across modules is exported.

These are the rules of docs/architecture.md, checked on the source itself (``ast``), so a
change that breaks one fails here rather than in review: the engine's layers and what each
may import, no import circle, and the size of a room.
"""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PRODUCT = sorted(
    [*ROOT.glob("engine/**/*.py"), *ROOT.glob("dashboard/*.py"), *ROOT.glob("pages/*.py"), ROOT / "app.py"]
)
LIBRARY = [p for p in PRODUCT if p.relative_to(ROOT).parts[0] != "pages" and p.name not in ("__main__.py", "app.py")]
"""The importable modules: pages and app.py are scripts Streamlit runs, ``__main__`` runs the CLI."""


def imports(path: Path) -> list[tuple[str, list[str], int]]:
    """Every ``import X`` / ``from X import a, b`` of a file, with its line, at any depth (lazy imports too)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
    return out


def where(path: Path, line: int) -> str:
    return f"{path.relative_to(ROOT)}:{line}"


def module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


ENGINE = {module_name(p): p for p in PRODUCT if p.relative_to(ROOT).parts[0] == "engine"}

LAYERS: list[tuple[str, set[str]]] = [
    ("base", set()),
    ("envs", {"base"}),
    ("method", {"base"}),
    ("spec", {"base", "envs", "method"}),
    ("store", {"base"}),
    ("training", {"base", "envs", "method", "spec"}),
    ("running", {"base", "envs", "method", "spec", "store", "training"}),
    ("reports", {"base", "envs", "method", "spec", "store", "training", "running"}),
    ("cli", {"base", "envs", "method", "spec", "store", "training", "running", "reports"}),
]
"""The engine's layers from the bottom up, each with the layers it may import (docs/architecture.md)."""
BASE = {"engine.errors", "engine.inputs"}
TOP = {"engine", "engine.cli", "engine.arguments", "engine.console", "engine.__main__"}


def layer_of(module: str) -> str:
    """The layer an engine module belongs to: its package under engine/, or base or cli for the top-level ones."""
    if module in BASE:
        return "base"
    if module in TOP:
        return "cli"
    return module.split(".")[1]


def engine_imports(path: Path, modules: dict[str, Path] = ENGINE) -> list[tuple[str, int]]:
    """The engine modules a file imports, at any depth: ``from engine.x import y`` names ``engine.x.y`` where that is
    a module of its own (a submodule), else ``engine.x``."""
    out = []
    for module, names, line in imports(path):
        if module.split(".")[0] != "engine":
            continue
        subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules]
        out += [(m, line) for m in subs] or [(module, line)]
        if subs and len(subs) < len(names):
            out.append((module, line))
    return out


def test_product_modules_import_only_names_their_source_exports():
    wrong = []
    for path in PRODUCT:
        for module, names, line in imports(path):
            if module.split(".")[0] not in ("engine", "dashboard"):
                continue
            target = importlib.import_module(module)
            exported = getattr(target, "__all__", None)
            for name in names:
                if hasattr(target, "__path__") and importlib.util.find_spec(f"{module}.{name}") is not None:
                    continue  # a submodule of a package
                if exported is None or name not in exported:
                    wrong.append(f"{where(path, line)}: {module}.{name} is not in {module}.__all__")
    assert not wrong, "\n".join(wrong)


def test_every_name_in_all_exists():
    for path in LIBRARY:
        module = module_name(path)
        target = importlib.import_module(module)
        missing = [n for n in getattr(target, "__all__", []) if not hasattr(target, n)]
        assert not missing, f"{module}.__all__ names {missing}, which it does not define"


@pytest.mark.parametrize(
    ("room", "forbidden"),
    [
        ("engine", ("streamlit", "dashboard", "pages", "tests", "benchmarks")),
        ("dashboard", ("pages", "tests", "benchmarks", "stable_baselines3", "torch")),
        ("pages", ("tests", "benchmarks", "stable_baselines3", "torch")),
    ],
)
def test_rooms_import_nothing_from_the_rooms_above_them(room, forbidden):
    wrong = [
        f"{where(path, line)}: imports {module}"
        for path in PRODUCT
        if path.relative_to(ROOT).parts[0] == room
        for module, _, line in imports(path)
        if module.split(".")[0] in forbidden
    ]
    assert not wrong, "\n".join(wrong)


def test_every_engine_module_belongs_to_a_layer_and_the_layers_are_ordered():
    names = [name for name, _ in LAYERS]
    for i, (name, may) in enumerate(LAYERS):
        assert may <= set(names[:i]), f"layer {name} may import a layer above it: {sorted(may - set(names[:i]))}"
    unplaced = sorted(m for m in ENGINE if layer_of(m) not in names)
    assert not unplaced, f"engine modules in no layer of LAYERS (docs/architecture.md): {unplaced}"


def upward(modules: dict[str, Path]) -> list[str]:
    """Every import of ``modules`` into a layer its own layer may not import."""
    may = dict(LAYERS)
    return [
        f"{path}:{line}: {name} ({layer_of(name)}) imports {target} ({layer_of(target)})"
        for name, path in modules.items()
        for target, line in engine_imports(path, modules)
        if layer_of(target) != layer_of(name) and layer_of(target) not in may[layer_of(name)]
    ]


def circles(modules: dict[str, Path]) -> list[str]:
    """Every import circle among ``modules``, each as ``a -> b -> a``."""
    import networkx as nx

    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    for name, path in modules.items():
        graph.add_edges_from((name, t) for t, _ in engine_imports(path, modules) if t != name and t in modules)
    found = []
    for cycle in nx.simple_cycles(graph):
        start = cycle.index(min(cycle))  # each circle written from its first module, so that the message is stable
        found.append(" -> ".join([*cycle[start:], *cycle[:start], cycle[start]]))
    return sorted(found)


def test_engine_imports_only_go_down_to_the_layers_each_may_import():
    wrong = upward(ENGINE)
    assert not wrong, "\n".join(wrong)


def test_no_import_circle_anywhere_in_the_engine():
    """Lazy imports inside functions count too: a circle of them is a circle a reader has to untie."""
    found = circles(ENGINE)
    assert not found, "import circles:\n" + "\n".join(found)


def test_the_checks_see_a_lazy_circle_and_an_upward_import(tmp_path):
    """The two checks above can fail: two modules that import each other, one of them inside a function, are a
    circle; a store module that imports training imports upward."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("def f():\n    from engine.store.b import g\n")
    b.write_text("from engine.store.a import f\nimport engine.training.sb3\n\ndef g():\n    return f\n")
    modules = {"engine.store.a": a, "engine.store.b": b}
    assert circles(modules) == ["engine.store.a -> engine.store.b -> engine.store.a"]
    assert upward(modules) == [f"{b}:2: engine.store.b (store) imports engine.training.sb3 (training)"]


MAX_MODULE_LINES = 600
MAX_CLASS_LINES = 300


def test_no_product_module_over_600_lines_and_no_class_over_300():
    """A room that has grown past these holds two concerns; split it by concern (docs/architecture.md)."""
    long_modules = [
        f"{path.relative_to(ROOT)}: {n} lines"
        for path in PRODUCT
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    long_classes = [
        f"{where(path, node.lineno)}: class {node.name}, {node.end_lineno - node.lineno + 1} lines"
        for path in PRODUCT
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > MAX_CLASS_LINES
    ]
    assert not long_modules + long_classes, "\n".join(long_modules + long_classes)


def test_planning_and_reading_stay_free_of_torch_and_gymnasium():
    """``engine plan``, the estimates and every dashboard page read results without importing the training stack."""
    code = (
        "import sys, engine, engine.method.planning, engine.reports.experiment, engine.running.estimates\n"
        "heavy = [m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", f"importing the planning side pulled in {out.stdout.strip()}"


def test_the_method_the_jobs_and_the_take_home_curriculum_import_no_torch():
    """The method's maths is pure; a job is plain data the head builds; ``Curriculum`` reads a file in any script."""
    method = [m for m in ENGINE if m.startswith("engine.method.")]
    code = (
        f"import sys, {', '.join(method)}, engine.training.jobs, engine.training.curriculum\n"
        "print(','.join(m for m in ('torch', 'stable_baselines3') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", f"importing them pulled in {out.stdout.strip()}"


def documented_rooms() -> set[str]:
    """The engine files docs/architecture.md's tables name: a row's first cell, siblings written by name alone."""
    rooms = set()
    for line in (ROOT / "docs" / "architecture.md").read_text().splitlines():
        cells = line.split("|")
        if len(cells) < 3:
            continue
        for cell in cells[1:3]:
            tokens = re.findall(r"`([^`]+)`", cell)
            if not tokens or not tokens[0].startswith("engine/"):
                continue
            folder = tokens[0].rsplit("/", 1)[0]
            rooms |= {t if "/" in t else f"{folder}/{t}" for t in tokens if t.endswith(".py")}
    return rooms


def defines_something(path: Path) -> bool:
    return any(isinstance(n, ast.FunctionDef | ast.ClassDef) for n in ast.parse(path.read_text()).body)


def test_the_architecture_docs_room_tables_match_the_tree():
    """Every engine module is a row (a package's ``__init__`` that defines nothing is its face, not a room)."""
    tree = {str(p.relative_to(ROOT)) for p in ENGINE.values() if p.name != "__init__.py" or defines_something(p)} | {
        "engine/__main__.py"
    }
    documented = documented_rooms()
    assert not tree - documented, f"engine files docs/architecture.md does not name: {sorted(tree - documented)}"
    assert not documented - tree, f"docs/architecture.md names files that do not exist: {sorted(documented - tree)}"


def test_workers_are_started_from_the_project_root():
    """The launcher's worker and every Ray worker import ``engine`` from the project root, wherever the module sits."""
    from engine.running.launcher import PROJECT_ROOT

    assert PROJECT_ROOT == ROOT
    assert (PROJECT_ROOT / "engine" / "__init__.py").is_file()


def test_every_table_of_the_dashboard_writes_a_missing_value_as_a_dash_not_none():
    """Issue 34 #8: Streamlit writes a missing cell "None" unless told; every ``dataframe`` call is told."""
    untold = []
    for path in sorted([*(ROOT / "pages").glob("*.py"), *(ROOT / "dashboard").glob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "dataframe":
                given = {k.arg: k.value for k in node.keywords}
                if not (isinstance(given.get("placeholder"), ast.Name) and given["placeholder"].id == "MISSING"):
                    untold.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert untold == []
    from dashboard.formatting import MISSING

    assert MISSING == "—"


def magic_writes(source: str) -> list[int]:
    """The lines of a page script whose statement Streamlit's magic would write on the page: a bare value
    (a string, a name, an attribute...) that is not a docstring. A call's value is left out: the pages call
    Streamlit for what it draws and nothing else's value is kept."""
    tree = ast.parse(source)
    scopes = (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    docstrings = {
        id(node.body[0])
        for node in ast.walk(tree)
        if isinstance(node, scopes) and node.body and isinstance(node.body[0], ast.Expr)
        if isinstance(node.body[0].value, ast.Constant) and isinstance(node.body[0].value.value, str)
    }
    calls = (ast.Call, ast.Await, ast.Yield, ast.YieldFrom)
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and id(node) not in docstrings and not isinstance(node.value, calls)
    ]


def test_no_page_script_holds_a_bare_value_that_streamlit_would_write_on_the_page():
    """A docstring under a page's constant is a comment to a reader but text on the page to Streamlit (the
    Setup page once showed its probes' docstring under the upload box)."""
    scripts = [ROOT / "app.py", *sorted((ROOT / "pages").glob("*.py"))]
    found = [where(path, line) for path in scripts for line in magic_writes(path.read_text())]
    assert not found, "bare values on the page:\n" + "\n".join(found)


def test_streamlit_writes_a_bare_string_and_the_check_sees_it():
    """The premise, from Streamlit itself: a headless run of a script with a docstring under a constant draws
    it, and leaves the module's docstring out; the check flags that line and only that one."""
    from streamlit.testing.v1 import AppTest

    source = '"""The module."""\nimport streamlit as st\n\nKEY = 1\n"""About KEY."""\nst.write("drawn")\n'
    app = AppTest.from_string(source).run()
    assert [m.value for m in app.markdown] == ["About KEY.", "drawn"]
    assert magic_writes(source) == [5]
