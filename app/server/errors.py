"""Exception handlers: bad input is a 4xx with a message, never a 5xx.

- ``RequestValidationError`` (pydantic) → 422 as FastAPI answers it, less the echoed
  input;
- ``InputInvalid`` (domain validation) → 422, in the same format;
- ``plant.InvalidParameter`` escaping elsewhere → 422 with its message;
- ``IntegrityError`` (a duplicate, or a reference still in use) → 409;
- ``DataError`` (a value the database cannot hold) → 422;
- the messages are in the request's language (``i18n``): in French, pydantic's own
  messages are worded again from their ``type`` and ``ctx`` (``lang_fr.PYDANTIC``;
  a type not there keeps pydantic's English); English is pydantic's, unchanged;
- anything else is caught by ``logs.RequestIdMiddleware``: 500 with the request id,
  logged without the exception's message (it may quote patient data).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from plant import InvalidParameter

from . import lang_fr
from .i18n import N_, current, tr
from .validation import InputInvalid

__all__ = ["install"]


_FRAMEWORK = (  # the framework's own details (FastAPI's, Starlette's), said again by tr
    N_("Not authenticated"),
    N_("Not Found"),
    N_("Method Not Allowed"),
)


def install(app: FastAPI) -> None:
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(RequestValidationError, _request_invalid)
    app.add_exception_handler(InputInvalid, _input_invalid)
    app.add_exception_handler(InvalidParameter, _invalid_parameter)
    app.add_exception_handler(IntegrityError, _integrity)
    app.add_exception_handler(DataError, _data)


async def _request_invalid(_request: Request, exc: Exception) -> JSONResponse:
    """FastAPI's 422, without echoing the input: it may be patient data, or not even
    JSON-serialisable (a NaN that pydantic refused would turn the 422 into a 500)."""
    assert isinstance(exc, RequestValidationError)
    detail = [{k: e[k] for k in ("loc", "msg", "type") if k in e} for e in exc.errors()]
    if current() == "fr":
        for out, error in zip(detail, exc.errors(), strict=True):
            out["msg"] = pydantic_french(error)
    return JSONResponse({"detail": detail}, status_code=422)


def pydantic_french(error: Mapping[str, Any]) -> str:
    """One pydantic error in French, from its ``type`` and ``ctx`` (numbers with a
    decimal comma); pydantic's own (English) message for a type not in
    ``lang_fr.PYDANTIC``. A validator's ``ValueError`` (``value_error``) is its message,
    which the validator wrote with ``tr``."""
    kind, ctx = str(error.get("type", "")), dict(error.get("ctx") or {})
    if kind in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    template = lang_fr.PYDANTIC.get(kind)
    if template is None:
        return str(error.get("msg", ""))
    words = {
        k: format(v, "g").replace(".", ",")  # French's decimal comma
        if isinstance(v, float)
        else _expected(v)
        if k == "expected"
        else str(v)
        for k, v in ctx.items()
    }
    try:
        return template.format(**words)
    except (KeyError, IndexError):  # a ctx pydantic words otherwise: its own message
        return str(error.get("msg", ""))


def _expected(value: Any) -> str:
    """pydantic's ``expected`` ("'a', 'b' or 'c'") with French's « ou »."""
    text = str(value)
    head, sep, tail = text.rpartition(" or ")
    return f"{head} ou {tail}" if sep else text


async def _http(request: Request, exc: Exception) -> Response:
    """FastAPI's own answer to an ``HTTPException``, its framework-made detail (a
    missing bearer token's "Not authenticated", a 404 of no route) in the request's
    language; the API's own details are already (``tr``)."""
    assert isinstance(exc, StarletteHTTPException)
    if exc.detail in _FRAMEWORK:
        exc = StarletteHTTPException(exc.status_code, tr(exc.detail), exc.headers)
    return await http_exception_handler(request, exc)


async def _input_invalid(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InputInvalid)
    return JSONResponse({"detail": [e.as_dict() for e in exc.errors]}, status_code=422)


async def _invalid_parameter(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=422)


async def _integrity(_request: Request, _exc: Exception) -> JSONResponse:
    return JSONResponse(
        {"detail": tr("the change conflicts with existing data (a duplicate, or a record in use)")},
        status_code=409,
    )


async def _data(_request: Request, _exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": tr("a value cannot be stored (out of range)")}, status_code=422)
