"""Schemathesis against /openapi.json: whatever a client sends, the API never answers 5xx,
and every answer is one the schema documents (status code, content type, body)."""

import schemathesis
from conftest import episode_row
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from backend.api.app import create_app
from trainer.presets import preset_config

# Live streams never end by design: they are fuzzed as the server stops (app.state.closing),
# when each ends after its first events.
STREAMS = ("/events",)
CONFORMANCE = [response_schema_conformance, status_code_conformance, content_type_conformance]


def test_no_server_errors(settings):
    import dataclasses

    from fastapi.testclient import TestClient

    # The viewer on (port 0: any free one), so its routes are fuzzed for real too.
    app = create_app(dataclasses.replace(settings, viewer_port=0))
    with TestClient(app):  # runs the lifespan: starts (and at the end stops) the viewer
        assert app.state.viewer is not None
        fuzz_every_operation(app)


def fuzz_every_operation(app) -> None:
    store = app.state.store
    run, _ = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_points(run, [(u, 16 * u, "fusion/beta_v", 0.2) for u in range(1, 50)])
    store.add_episodes(run, [episode_row("1", 0.5, scene_id="tiny-000")])
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    failures, tried = [], []
    for result in schema.get_all_operations():
        operation = result.ok()
        if operation.path.endswith(STREAMS):
            app.state.closing.set()
        else:
            app.state.closing.clear()
        tried.append(f"{operation.method.upper()} {operation.path}")

        @given(case=operation.as_strategy())
        @hypothesis_settings(
            max_examples=20, deadline=None, suppress_health_check=list(HealthCheck)
        )
        def fuzz(case):
            # The header a non-browser client sends (api/guard.py): without it a body-less
            # change is refused before its route, which would then go unfuzzed.
            response = case.call(headers={"x-avnav-client": "fuzz"})
            if response.status_code >= 500:
                failures.append((case.method, case.formatted_path, case.query, case.body,
                                 response.status_code, response.text[:300]))  # fmt: skip
            try:  # the answer is one the schema documents: status, content type and body
                case.validate_response(response, checks=CONFORMANCE)
            except Exception as exc:  # schemathesis raises a group of failures
                failures.append((case.method, case.formatted_path, response.status_code,
                                 str(exc)[:300]))  # fmt: skip

        fuzz()
    app.state.closing.clear()
    paths = {t.split(" ", 1)[1] for t in tried}
    assert {"/api/events", "/api/runs/{run_id}/events", "/api/runs/{run_id}/rerun"} <= paths
    assert len(tried) >= 21, tried
    assert not failures, failures[:5]
