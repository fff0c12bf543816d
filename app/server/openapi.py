"""The OpenAPI document says every answer the API gives (issue 11: schemathesis's
stateful run, ``tests/server/test_schemathesis.py``, checks each status and body
against it).

FastAPI documents a route's own answers and, where there are parameters or a body,
``422`` with ``HTTPValidationError`` (``detail``: a list of ``{loc, msg, type}``). The
API also gives, on every route of a kind, answers no route declares, and
:func:`complete` adds them to the document (never over a route's own description):

- ``401`` (``Error``: ``{"detail": "<why>"}``) on every route with a security scheme
  (no, an expired or a revoked token);
- ``404`` on every route with a path parameter: the record, or the action, is not
  there (or belongs to another therapist: the same answer);
- ``400`` (a body that cannot be parsed at all: not UTF-8, a broken multipart) and
  ``413`` (a body over ``EXOREHAB_MAX_BODY_BYTES``, ``app.server.limits``) on every
  route with a request body;
- ``404`` also where a body names the record a route acts on (``_BODY_REFERENCES``:
  ``POST /sessions``' ``patient_id``);
- ``422``'s ``detail`` is a list (the schema's checks) **or** one sentence (a domain
  check that reads better as one: "unknown controller …", "the plan does not fit this
  patient: …"); both have always been answered, and the UI reads both
  (``static/js/api.js``).

Imports nothing from the project.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["ERROR_SCHEMA", "complete", "install"]

ERROR_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "Error",
    "properties": {"detail": {"type": "string", "title": "Detail"}},
    "required": ["detail"],
}
_ERROR_REF = {"$ref": "#/components/schemas/Error"}
# (method, path) → why a 404 answers it although it has no path parameter
_BODY_REFERENCES = {("post", "/api/v1/sessions"): "the patient is not there"}
_METHODS = ("get", "put", "post", "delete", "patch", "options", "head", "trace")


def _error(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": _ERROR_REF}}}


def complete(document: dict[str, Any]) -> dict[str, Any]:
    """``document`` (FastAPI's ``app.openapi()``) with the answers above; in place."""
    schemas = document.setdefault("components", {}).setdefault("schemas", {})
    schemas.setdefault("Error", ERROR_SCHEMA)
    validation = schemas.get("HTTPValidationError")
    if validation is not None:
        listed = validation["properties"]["detail"]
        if "anyOf" not in listed:
            validation["properties"]["detail"] = {
                "anyOf": [
                    {k: v for k, v in listed.items() if k != "title"},
                    {"type": "string"},
                ],
                "title": "Detail",
            }
    for path, item in document.get("paths", {}).items():
        shared = item.get("parameters", [])
        for method in _METHODS:
            operation = item.get(method)
            if operation is None:
                continue
            responses = operation.setdefault("responses", {})
            parameters = [*shared, *operation.get("parameters", [])]
            if operation.get("security"):
                responses.setdefault("401", _error("not signed in, or the token is not valid"))
            if any(p.get("in") == "path" for p in parameters):
                responses.setdefault("404", _error("not found"))
            if (method, path) in _BODY_REFERENCES:
                responses.setdefault("404", _error(_BODY_REFERENCES[method, path]))
            if "requestBody" in operation:
                responses.setdefault("400", _error("the body cannot be parsed"))
                responses.setdefault("413", _error("the body is too large"))
    return document


def install(app: Any) -> None:
    """Make ``app.openapi()`` (FastAPI's, cached) return the completed document."""
    build: Callable[[], dict[str, Any]] = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = complete(build())
        return app.openapi_schema

    app.openapi = openapi
