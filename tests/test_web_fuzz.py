"""The API fuzzed from its own OpenAPI schema (schemathesis): no 5xx, answers as documented.

Bounded here (``FLOWDIR_FUZZ_EXAMPLES`` per operation, default 20: about 300 cases,
well under a minute); ``make fuzz`` runs many more.
"""

from __future__ import annotations

import os

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from flowdir.web import create_app  # noqa: E402
from flowdir.web.jobs import JobResult  # noqa: E402
from flowdir.web.options import check_video_options  # noqa: E402

EXAMPLES = int(os.environ.get("FLOWDIR_FUZZ_EXAMPLES", "20"))


def _quick(path, *, progress, cancel, outdir, filename, **options):
    """Checks options as a video job does, runs in no time."""
    progress(1.0, "done")
    return JobResult({"pairs": 0}, [], [])


_quick.check_options = check_video_options  # type: ignore[attr-defined]


def _app():
    """The app, started once: schemathesis runs each call through its own lifespan."""
    import contextlib
    import tempfile

    app = create_app(data_dir=tempfile.mkdtemp(prefix="flowdir-fuzz-"), runner=_quick,
                     max_upload_mb=2)  # fmt: skip
    app.state.jobs.start()

    @contextlib.asynccontextmanager
    async def once(_app):
        yield

    app.router.lifespan_context = once
    return app


schema = schemathesis.openapi.from_asgi("/openapi.json", _app())


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
@pytest.mark.timeout(600)
def test_api(case):
    case.call_and_validate(
        checks=[
            not_a_server_error,
            status_code_conformance,
            content_type_conformance,
            response_schema_conformance,
        ]
    )
