"""Property-based run over the OpenAPI spec: whatever the input, never a 5xx.

Schemathesis generates valid and invalid requests (both generation modes) for every
operation, bounded to ``MAX_EXAMPLES`` each, with no example database on disk. They
are sent in-process to the app, authenticated as an admin who owns a patient (so
``/patients/{id}`` sometimes hits a real record). The ``client`` fixture runs the
lifespan, on a fresh database per operation; schemathesis's own ASGI client is used
unentered, so it never starts a second lifespan.
"""

from __future__ import annotations

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.python.asgi import ASGIClient

from app.server import Settings, create_app

from .conftest import add_user, patient_body, token_headers

MAX_EXAMPLES = 25  # per operation; with shrinking on failure only
REQUEST_TIMEOUT_S = 10.0  # a request that hangs fails the test instead of stalling it


@pytest.fixture
def admin_headers(client: TestClient) -> dict[str, str]:
    headers = token_headers(client.app, add_user(client.app, "fuzz-admin", "admin"))
    r = client.post("/api/v1/patients", json=patient_body(), headers=headers)
    assert r.status_code == 201
    return headers


# The spec does not depend on settings: build it without their side effects (no data
# directory, no key file) at collection; each test then runs against its own app.
schema = schemathesis.openapi.from_dict(create_app(Settings.model_construct()).openapi())


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_no_input_gives_a_server_error(case, client, admin_headers):
    response = case.call(
        base_url="http://testserver",
        session=ASGIClient(client.app),
        headers=admin_headers,
        timeout=REQUEST_TIMEOUT_S,
    )
    case.validate_response(response, checks=[not_a_server_error])
