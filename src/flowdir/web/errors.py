"""One JSON shape for every error the API answers.

``{"error": code, "message": text, "field": name or null, "errors": [{"field", "message"}]}``
— ``field`` names the request field at fault (``dx``, ``dt``, ``file``, ``job_id`` …),
so that a page can put the message next to the right input.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..motion import FlowdirError

__all__ = ["ApiError", "error_body", "install_handlers"]

# Names FlowdirError messages start with or mention, mapped to the API's field names.
_MOTION_FIELDS = {
    "dx": "dx",
    "dy": "dy",
    "dt": "dt",
    "fps": "fps",
    "reference": "reference",
    "y_axis": "y_axis",
    "angle_range": "range",
    "sigma_px": "sigma_px",
    "sigma_dt": "sigma_dt",
    "noise_floor": "noise_floor",
}
_FIELD_RE = re.compile(r"\b(" + "|".join(_MOTION_FIELDS) + r")\b")

_CODES = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 409: "conflict",
          410: "gone", 413: "too_large", 422: "invalid_input", 429: "busy",
          503: "unavailable"}  # fmt: skip


class ApiError(Exception):
    """An error answer: HTTP status, message and (optionally) the field at fault."""

    def __init__(self, status: int, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.field = status, message, field


def error_body(
    status: int, message: str, field: str | None = None, errors: list[dict] | None = None
) -> dict[str, Any]:
    return {
        "error": _CODES.get(status, "error"),
        "message": message,
        "field": field,
        "errors": errors if errors is not None else [{"field": field, "message": message}],
    }


def _json(status: int, body: dict[str, Any], headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(body, status_code=status, headers=headers)


def flowdir_error_field(exc: FlowdirError) -> str | None:
    """The API field a FlowdirError's message is about (its first field name)."""
    m = _FIELD_RE.search(str(exc))
    return _MOTION_FIELDS[m.group(1)] if m else None


def _validation_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    seen: set[str | None] = set()
    for err in exc.errors():
        loc = [p for p in err.get("loc", ()) if p not in ("body", "query", "path", "form")]
        field = str(loc[0]) if loc else None
        if field in seen:  # one message per field is plenty
            continue
        seen.add(field)
        kind = err.get("type", "")
        msg = str(err.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        if kind == "missing":
            msg = f"{field} is required"
        elif kind == "extra_forbidden":
            msg = f"{field} is not a field of this request"
        elif kind == "json_invalid":
            why = err.get("ctx", {}).get("error", msg)
            field, msg = None, f"the request body is not valid JSON ({why})"
        elif kind == "model_attributes_type" or (kind.endswith("_type") and not loc):
            field, msg = None, "the request body must be a JSON object"
        else:
            where = "".join(f"[{p}]" for p in loc[1:])
            prefix = f"{field}{where}"
            if field and not msg.startswith(field):
                msg = f"{prefix}: {msg}"
            if "input" in err and kind not in ("value_error",) and err["input"] is not None:
                got = repr(err["input"])
                if len(got) < 60:
                    msg += f"; got {got}"
        out.append({"field": field, "message": msg})
    return out


def install_handlers(app: FastAPI) -> None:
    """Make validation errors, FlowdirError, ApiError and HTTP errors answer :func:`error_body`."""

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = _validation_errors(exc)
        first = errors[0] if errors else {"field": None, "message": "invalid request"}
        return _json(422, error_body(422, first["message"], first["field"], errors))

    @app.exception_handler(FlowdirError)
    async def _flowdir(_request: Request, exc: FlowdirError) -> JSONResponse:
        return _json(422, error_body(422, str(exc), flowdir_error_field(exc)))

    @app.exception_handler(ApiError)
    async def _api(_request: Request, exc: ApiError) -> JSONResponse:
        return _json(exc.status, error_body(exc.status, exc.message, exc.field))

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        message = exc.detail if isinstance(exc.detail, str) else "error"
        if exc.status_code == 404 and message == "Not Found":
            message = "no such page or API endpoint"
        return _json(exc.status_code, error_body(exc.status_code, message), exc.headers)
