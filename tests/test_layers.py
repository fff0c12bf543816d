"""The layering rule, checked on the source: plant ← control ← app, never upward."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {"plant": {"plant"}, "control": {"plant", "control"}, "app": {"app", "control", "plant"}}


def _project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out & set(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_only_go_down_the_layers(package: str) -> None:
    bad = {
        str(p.relative_to(ROOT)): sorted(_project_imports(p) - ALLOWED[package])
        for p in (ROOT / package).rglob("*.py")
    }
    assert {k: v for k, v in bad.items() if v} == {}


def test_control_never_depends_on_python_control() -> None:
    """Our ``control`` package shadows the unrelated python-control library."""
    text = (ROOT / "pyproject.toml").read_text().lower()
    assert (
        '"control' not in text.split("[project.optional-dependencies]")[0].split("dependencies")[1]
    )
