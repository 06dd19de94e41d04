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
from pydantic import BaseModel
from pydantic import Field as PydField
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..motion import FlowdirError

__all__ = [
    "ApiError",
    "ErrorBody",
    "error_body",
    "error_responses",
    "install_handlers",
    "web_message",
]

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

_BRANCHES = {"float", "int", "str", "bool", "list", "dict"}
_FILE_FIELDS = {"frame0", "frame1", "file"}

_CODES = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 409: "conflict",
          410: "gone", 413: "too_large", 422: "invalid_input", 429: "busy",
          503: "unavailable"}  # fmt: skip


class ApiError(Exception):
    """An error answer: HTTP status, message, the field at fault and extra headers."""

    def __init__(
        self,
        status: int,
        message: str,
        field: str | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status, self.message, self.field, self.headers = status, message, field, headers


class FieldError(BaseModel):
    field: str | None = PydField(
        description="The request field at fault (null: none in particular)."
    )
    message: str


class ErrorBody(BaseModel):
    """What every error answer holds."""

    error: str = PydField(description="A code: invalid_input, not_found, too_large, busy, …")
    message: str = PydField(description="What went wrong, in words.")
    field: str | None = PydField(
        description="The request field at fault: frame0, dx, options.roi, job_id, body, …"
    )
    errors: list[FieldError] = PydField(description="Every fault found, one per field.")


_DESCRIPTIONS = {
    400: "The request cannot be read; `field` is `body`.",
    404: "No such job, upload or file; `field` names the id.",
    405: "Method not allowed.",
    409: "Not possible in the job's state; `field` names it.",
    410: "Gone: can no longer be made.",
    413: "Too large; `field` names the upload at fault.",
    422: "Bad input; `field` names it.",
    429: "Too many jobs waiting; try again after `Retry-After` seconds.",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for ``codes``, each with the error body's schema."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        entry: dict[str, Any] = {
            "model": ErrorBody,
            "description": _DESCRIPTIONS.get(code, "Error"),
        }
        if code == 429:
            entry["headers"] = {
                "Retry-After": {"description": "Seconds to wait", "schema": {"type": "integer"}}
            }
        out[code] = entry
    return out


_FLAG = re.compile(r"(?<![\w-])--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)")


def web_message(text: str) -> str:
    """A library message for the web: CLI flags (``--fps``) become option names (``fps``)."""
    return _FLAG.sub(lambda m: m.group(1).replace("-", "_"), text)


def error_body(
    status: int, message: str, field: str | None = None, errors: list[dict] | None = None
) -> dict[str, Any]:
    message = web_message(message)
    if errors is not None:
        errors = [{**e, "message": web_message(str(e.get("message", "")))} for e in errors]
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
        # a union's branch ('dx[float]', 'function-before[...]') is no part of the field's name
        loc = [p for p in loc if not (isinstance(p, str) and ("[" in p or p in _BRANCHES))]
        field = str(loc[0]) if loc else "body"
        if field in seen:  # one message per field is plenty
            continue
        seen.add(field)
        kind = err.get("type", "")
        msg = str(err.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        if kind == "missing":
            msg = f"{field} is required"
        elif kind in ("is_instance_of", "class_instance") or (
            "UploadFile" in msg and field in _FILE_FIELDS
        ):
            msg = f"{field} must be a file (a multipart file field), not text"
        elif kind == "extra_forbidden":
            msg = f"{field} is not a field of this request"
        elif kind == "json_invalid":
            why = err.get("ctx", {}).get("error", msg)
            field, msg = "body", f"the request body is not valid JSON ({why})"
        elif kind == "model_attributes_type" or (kind.endswith("_type") and not loc):
            field, msg = "body", "the request body must be a JSON object"
        else:
            where = "".join(f"[{p}]" for p in loc[1:])
            prefix = f"{field}{where}"
            if field and not msg.startswith(field):
                msg = f"{prefix}: {msg[:1].lower()}{msg[1:]}"
            if "input" in err and kind not in ("value_error",) and err["input"] is not None:
                got = repr(err["input"])
                if len(got) < 60:
                    msg += f"; got {got}"
        out.append({"field": field, "message": msg})
    return out


def install_handlers(app: FastAPI) -> None:
    """Make validation errors, FlowdirError, ApiError and HTTP errors answer :func:`error_body`."""

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = _validation_errors(exc)
        first = errors[0] if errors else {"field": "body", "message": "invalid request"}
        kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if (
            first["field"] == "body"
            and kind
            and kind != "application/json"
            and ("JSON" in first["message"])
        ):
            first = {
                "field": "body",
                "message": f"the request body must be JSON sent as application/json, not {kind}",
            }
            errors = [first]
        return _json(422, error_body(422, first["message"], first["field"], errors))

    @app.exception_handler(FlowdirError)
    async def _flowdir(_request: Request, exc: FlowdirError) -> JSONResponse:
        return _json(422, error_body(422, str(exc), flowdir_error_field(exc)))

    @app.exception_handler(ApiError)
    async def _api(_request: Request, exc: ApiError) -> JSONResponse:
        return _json(exc.status, error_body(exc.status, exc.message, exc.field), exc.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        message = exc.detail if isinstance(exc.detail, str) else "error"
        field = None
        if exc.status_code == 404 and message == "Not Found":
            message = "no such page or API endpoint"
        elif exc.status_code == 405:
            message = "this endpoint does not take that method"
        elif exc.status_code == 400:  # the body could not be read at all
            message, field = _unreadable_body(exc), "body"
        return _json(exc.status_code, error_body(exc.status_code, message, field), exc.headers)


def _unreadable_body(exc: StarletteHTTPException) -> str:
    """Why a body could not be parsed, in words (FastAPI says only that it could not)."""
    cause = exc.__cause__ or exc.__context__
    if isinstance(cause, UnicodeDecodeError):
        return "the request body is not valid UTF-8 text"
    text = str(cause or "")
    if "digits" in text or "integer string conversion" in text:
        return "a number in the request body has too many digits"
    if (
        "multipart" in text.lower()
        or "boundary" in text.lower()
        or "multipart" in str(exc.detail).lower()
    ):
        return f"the request body is not valid multipart form data ({text or exc.detail})"
    if cause is not None and text:
        return f"the request body cannot be read ({text[:200]})"
    return str(exc.detail) if isinstance(exc.detail, str) else "the request body cannot be read"
