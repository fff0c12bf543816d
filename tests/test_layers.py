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


def _absolute_imports(path: Path) -> set[str]:
    """Every module ``path`` imports, relative imports resolved (``app.server.db``…)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1]
            prefix = ".".join(base) if node.level else ""
            mod = ".".join(p for p in (prefix, node.module or "") if p)
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


@pytest.mark.parametrize(
    ("inner", "forbidden"),
    [
        # the runtime knows nothing of the web server, its database or the 3D views
        (
            "app/runtime",
            ("app.server", "app.viewer", "fastapi", "starlette", "sqlalchemy", "viser"),
        ),
        # the safety layer sits between controller and plant, independent of both
        ("app/safety.py", ("app.server", "app.viewer", "app.runtime", "control")),
    ],
)
def test_inner_layers_of_app_import_nothing_of_the_outer(inner: str, forbidden) -> None:
    root = ROOT / inner
    files = [root] if root.is_file() else sorted(root.rglob("*.py"))
    bad = {
        str(p.relative_to(ROOT)): sorted(
            m
            for m in _absolute_imports(p)
            if any(m == f or m.startswith(f + ".") for f in forbidden)
        )
        for p in files
    }
    assert {k: v for k, v in bad.items() if v} == {}


def test_routers_live_with_the_routers() -> None:
    """The viewer's WebSocket relay is a router: it lives in app/server/routers, and
    nothing outside the server defines routes."""
    outside = [p for d in ("app/viewer", "app/runtime") for p in (ROOT / d).rglob("*.py")]
    bad = [str(p.relative_to(ROOT)) for p in outside if "APIRouter(" in p.read_text()]
    assert bad == []
