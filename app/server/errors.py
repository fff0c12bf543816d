"""Exception handlers: bad input is a 4xx with a message, never a 5xx.

- ``RequestValidationError`` (pydantic) → 422 as FastAPI answers it, less the echoed
  input;
- ``InputInvalid`` (domain validation) → 422, in the same format;
- ``plant.InvalidParameter`` escaping elsewhere → 422 with its message;
- ``IntegrityError`` (a duplicate, or a reference still in use) → 409;
- ``DataError`` (a value the database cannot hold) → 422;
- anything else is caught by ``logs.RequestIdMiddleware``: 500 with the request id,
  logged without the exception's message (it may quote patient data).
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, IntegrityError

from plant import InvalidParameter

from .validation import InputInvalid

__all__ = ["install"]


def install(app: FastAPI) -> None:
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
    return JSONResponse({"detail": detail}, status_code=422)


async def _input_invalid(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InputInvalid)
    return JSONResponse({"detail": [e.as_dict() for e in exc.errors]}, status_code=422)


async def _invalid_parameter(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": str(exc)}, status_code=422)


async def _integrity(_request: Request, _exc: Exception) -> JSONResponse:
    return JSONResponse(
        {"detail": "the change conflicts with existing data (a duplicate, or a record in use)"},
        status_code=409,
    )


async def _data(_request: Request, _exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": "a value cannot be stored (out of range)"}, status_code=422)
