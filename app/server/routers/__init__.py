"""One router per domain, mounted under ``/api/v1`` by ``app.server.app``."""

from __future__ import annotations

from fastapi import APIRouter

from . import (
    assessments,
    audit,
    auth,
    clinic,
    events,
    exercises,
    patients,
    sessions,
    teach,
    users,
)

__all__ = ["api_router"]

api_router = APIRouter()
api_router.include_router(auth.router)
api_router.include_router(users.router)
api_router.include_router(patients.router)
api_router.include_router(assessments.router)
api_router.include_router(exercises.router)
# before sessions: its paths must not take /sessions/{id}/events
api_router.include_router(events.router)
# before sessions too: POST /sessions/{id}/recording is not one of its /{id}/{action}
api_router.include_router(teach.router)
api_router.include_router(sessions.router)
api_router.include_router(audit.router)
api_router.include_router(clinic.router)
