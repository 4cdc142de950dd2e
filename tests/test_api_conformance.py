"""The API does what its OpenAPI document says, as schemathesis ``run --checks all`` judges it.

Every check (a schema-valid request is accepted, a schema-breaking one refused, OPTIONS and
undocumented methods answer with ``Allow``, responses as documented, ...) over every phase
(examples, coverage, fuzzing and stateful sequences along the links it infers), in-process
against the ASGI app; plus the bearer scheme, which RFC 9110 makes case-insensitive.
"""

import collections

import pytest
import schemathesis
from conftest import episode_row
from fastapi.testclient import TestClient
from schemathesis.config import SchemathesisConfig
from schemathesis.engine import events, from_schema
from schemathesis.engine.statistic import Statistic

from backend.api.app import create_app
from trainer.presets import preset_config

# What bounds the run (about 40 s on two cores): examples per operation and phase, and steps
# per stateful scenario. A fixed seed; schemathesis still adapts to the answers it gets, so the
# number of cases varies (1,700 to 4,400 here).
MAX_EXAMPLES = 10
MAX_STEPS = 10
SEED = 1


def _seed(store) -> None:
    """Two runs with points and an episode, so that ids and links lead somewhere."""
    run, _ = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_points(run, [(u, 16 * u, "fusion/beta_v", 0.2) for u in range(1, 50)])
    store.add_episodes(run, [episode_row("1", 0.5, scene_id="tiny-000")])


def _run_every_check(app) -> tuple[Statistic, list[str], collections.Counter]:
    """Every phase with every check; the tally, the errors and the scenarios run per phase."""
    config = SchemathesisConfig.from_dict(
        {
            "seed": SEED,
            "workers": 1,
            # The header a non-browser client sends (api/guard.py): without it a body-less
            # change is refused before its route, which would then go untested.
            "headers": {"X-AVNav-Client": "conformance"},
            "suppress-health-check": ["all"],
            "generation": {"max-examples": MAX_EXAMPLES, "database": "none"},
            "phases": {"stateful": {"max-steps": MAX_STEPS}},
        }
    )
    schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=config)
    statistic, errors, phases = Statistic(), [], collections.Counter()
    for event in from_schema(schema).execute():
        if isinstance(event, events.ScenarioFinished):
            statistic.on_scenario_finished(event.recorder)
            phases[event.phase.value] += 1
        elif isinstance(event, events.NonFatalError):
            errors.append(f"{event.label}: {str(event.value)[:300]}")
        elif isinstance(event, events.FatalError):
            errors.append(f"fatal: {event.exception!r}")
    return statistic, errors, phases


def _failures(statistic: Statistic) -> list[str]:
    """One line per failure: what, which check, and the request that shows it."""
    return [
        f"{label}: {type(f).__name__}: {f.title} [{getattr(group.response, 'status_code', '-')}]"
        f" {(group.code_sample or '')[:400]}"
        for label, groups in statistic.failures.items()
        for group in groups.values()
        for f in group.failures
    ]


def test_the_api_does_what_its_openapi_document_says(settings):
    app = create_app(settings)
    _seed(app.state.store)
    # Live streams never end by design: fuzzed as the server stops, each ends after its first
    # events (as in test_api_fuzz.py).
    app.state.closing.set()
    with TestClient(app):  # the lifespan (the Rerun viewers) around the whole run
        statistic, errors, phases = _run_every_check(app)
    failures = _failures(statistic)
    kinds = collections.Counter(f.split(": ")[1] for f in failures)
    assert statistic.total_cases > 1000, statistic.total_cases  # it did run, every phase:
    assert all(phases[p] for p in ("coverage", "fuzzing", "stateful")), phases
    assert not failures, f"{len(failures)} of {statistic.total_cases} cases: {dict(kinds)}\n" + (
        "\n".join(failures)
    )
    assert not errors, errors


@pytest.fixture
def token_client(settings):
    import dataclasses

    with TestClient(create_app(dataclasses.replace(settings, token="s3cret"))) as client:
        yield client


@pytest.mark.parametrize("scheme", ["Bearer", "bearer", "BEARER", "bEaReR"])
def test_the_bearer_scheme_is_case_insensitive(token_client, scheme):
    cancel = "/api/runs/999/cancel"  # past the token check: a 404
    r = token_client.post(cancel, json={}, headers={"Authorization": f"{scheme} s3cret"})
    assert r.status_code == 404, r.text
    wrong = token_client.post(cancel, json={}, headers={"Authorization": f"{scheme} s3crex"})
    assert wrong.status_code == 401 and wrong.headers["www-authenticate"] == "Bearer"


@pytest.mark.parametrize("header", ["Basic s3cret", "Bearers3cret", "Bearer", "s3cret", ""])
def test_only_a_bearer_token_passes(token_client, header):
    r = token_client.post("/api/runs/999/cancel", json={}, headers={"Authorization": header})
    assert r.status_code == 401


def test_options_says_which_methods_a_path_has_and_consents_to_no_other_site(client):
    preflight = {"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"}
    for path, methods in (
        ("/api/runs", {"GET", "POST"}),
        ("/api/runs/1", {"GET", "PATCH", "DELETE"}),
        ("/api/runs/batch", {"GET"}),
        ("/api/runs/1/cancel", {"POST"}),
    ):
        r = client.options(path, headers=preflight)
        assert r.status_code == 204, (path, r.status_code)
        assert set(r.headers["allow"].split(", ")) == methods | {"OPTIONS"}, path
        assert not any(h.startswith("access-control-") for h in r.headers), r.headers


def test_a_method_a_path_lacks_is_a_405_with_allow(client):
    r = client.patch("/api/runs/batch", json={})  # not PATCH /api/runs/{run_id}
    assert r.status_code == 405 and r.headers["allow"] == "GET, OPTIONS"
    assert r.headers["content-type"] == "application/json" and "PATCH" in r.json()["detail"]
    r = client.put("/api/runs/1", json={})
    assert r.status_code == 405 and "DELETE" in r.headers["allow"]
    missing = client.get("/api/nowhere")
    assert missing.status_code == 404 and missing.json()["detail"]


def test_options_still_checks_the_host(client):
    r = client.options("/api/runs", headers={"Host": "rebound.example"})
    assert r.status_code == 400 and "allow" not in r.headers
