"""The house's layout: which room may import what, and that every name used across modules is exported.

These are the rules of docs/architecture.md, checked on the source itself (``ast``), so a
change that breaks one fails here rather than in review.
"""

from __future__ import annotations

import ast
import importlib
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
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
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


def test_planning_and_reading_stay_free_of_torch_and_gymnasium():
    """``engine plan``, the estimates and every dashboard page read results without importing the training stack."""
    code = (
        "import sys, engine, engine.method.planning, engine.reports.experiment, engine.running.estimates\n"
        "heavy = [m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", f"importing the planning side pulled in {out.stdout.strip()}"
