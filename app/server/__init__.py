"""The sessions server: FastAPI app, database, access control (issue 4's foundation).

Public API::

    from app.server import Settings, create_app
    app = create_app(Settings())          # EXOREHAB_* environment variables

Modules: ``settings``, ``db`` and ``models`` (SQLAlchemy 2), ``migrate`` (Alembic,
applied at start-up), ``security`` (argon2, JWT, access dependencies), ``schemas``
(pydantic), ``validation`` (checks against the plant's limits), ``routers`` (one per
domain under ``/api/v1``), ``audit``, ``logs``, ``errors``, ``cli`` (``serve`` and
``admin create``).

Imports ``plant`` (patient and device limits) and the public ``control`` modules
(``trajectories``, ``references``) for the exercise library.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["Settings", "create_app"]

if TYPE_CHECKING:
    from .app import create_app
    from .settings import Settings


def __getattr__(name: str) -> Any:
    """Lazy: ``exorehab bench`` should not pay for importing FastAPI and the plant."""
    if name == "create_app":
        from .app import create_app

        return create_app
    if name == "Settings":
        from .settings import Settings

        return Settings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
