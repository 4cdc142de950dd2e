"""The HTTP API through the real app on a file SQLite database (rows written by the store)."""

import dataclasses

import pytest
from conftest import episode_row
from fastapi.testclient import TestClient

from backend.api.app import create_app
from backend.store import Store
from trainer.presets import preset_config


def test_health_schema_and_presets(client):
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["runs"] == {} and not health["token_required"]
    assert health["workers"] == []  # the dashboard says "no worker is running"
    schema = client.get("/api/config/schema").json()
    assert schema["additionalProperties"] is False
    # Every field names its section of the launch form, one of the sections listed in order.
    assert schema["sections"][:3] == ["environment", "model", "PPO"]
    assert {p["section"] for p in schema["properties"].values()} == set(schema["sections"])
    assert schema["properties"]["num_envs"]["section"] == "PPO"
    assert set(schema["properties"]["fusion"]["enum"]) == {
        "concat",
        "crfn",
        "crfn-nofc",
        "crfn-fixed",
        "concat-matched",
        "concat-ln",
        "attention",
    }
    presets = {p["name"]: p for p in client.get("/api/presets").json()}
    assert presets["replica-depth-crfn"]["config"]["fusion"] == "crfn"
    assert presets["replica-depth-crfn"]["group"].startswith("Table 1")
    assert "smoke" in presets


def test_create_list_filter_sort_and_paginate(client):
    r = client.post("/api/runs", json={"preset": "smoke", "seeds": 3, "tags": ["ablation"]})
    assert r.status_code == 201 and r.json()["ids"] == [1, 2, 3] and r.json()["sweep_id"] == 1
    r = client.post(
        "/api/runs", json={"preset": "smoke", "config": {"fusion": "concat"}, "name": "baseline"}
    )
    assert r.status_code == 201 and r.json()["ids"] == [4]
    page = client.get("/api/runs", params={"limit": 2}).json()
    assert page["total"] == 4 and [r["id"] for r in page["items"]] == [4, 3]
    page = client.get("/api/runs", params={"limit": 2, "offset": 2}).json()
    assert [r["id"] for r in page["items"]] == [2, 1]
    assert [r["id"] for r in client.get("/api/runs?sort=id").json()["items"]] == [1, 2, 3, 4]
    assert client.get("/api/runs?fusion=concat").json()["total"] == 1
    assert client.get("/api/runs?tag=ablation").json()["total"] == 3
    assert client.get("/api/runs?tag=ablat").json()["total"] == 0  # whole tags only
    assert client.get("/api/runs?q=BASE").json()["items"][0]["name"] == "baseline"
    assert client.get("/api/runs?status=queued").json()["total"] == 4
    assert client.get("/api/runs?status=running").json()["total"] == 0
    assert client.get("/api/runs?sweep_id=1").json()["total"] == 3
    detail = client.get("/api/runs/2").json()
    assert detail["config"]["seed"] == 1 and detail["seed"] == 1 and detail["status"] == "queued"
    assert detail["num_updates"] == preset_config("smoke").num_updates


def test_bad_input_is_a_clear_4xx(client):
    # A field's own rules are the document's (a 422 naming it); how fields go together, or a
    # path outside AVNAV_DATA, no schema can say: a 409.
    r = client.post("/api/runs", json={"preset": "smoke", "config": {"beta_init": -1}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "config.beta_init"
    r = client.post("/api/runs", json={"config": {"fusion": "nope"}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "config.fusion"
    r = client.post("/api/runs", json={"config": {"output_dir": "/etc"}})  # no paths from clients
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "config.output_dir"
    r = client.post("/api/runs", json={"config": {"dataset": "/etc"}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "config.dataset"
    r = client.post("/api/runs", json={"config": {"dataset": "soundspaces:/etc"}})  # a path
    assert r.status_code == 409 and r.json()["problems"][0]["field"] == "dataset"
    r = client.post("/api/sweeps", json={"grid": {"dataset": ["tiny", "soundspaces:../.."]}})
    assert r.status_code == 409 and "AVNAV_DATA" in r.json()["detail"]
    r = client.post("/api/runs", json={"config": {"num_envs": 5, "num_mini_batch": 2}})
    assert r.status_code == 409 and "must divide num_envs" in r.json()["detail"]
    r = client.post("/api/runs", json={"preset": "nope"})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "preset"
    r = client.post("/api/runs", json={"preset": "smoke", "surprise": 1})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "surprise"
    assert client.get("/api/runs/999").status_code == 404
    assert client.get("/api/runs/999").json()["detail"] == "run 999 does not exist"
    assert client.post("/api/runs/999/cancel", json={}).status_code == 404
    assert client.get("/api/runs/999/metrics?keys=a").status_code == 404
    assert client.get("/api/runs/999/episodes").status_code == 404
    assert client.get("/api/runs/99999999999999999999").status_code == 422
    assert client.get("/api/runs?sort=bogus").status_code == 422
    assert client.get("/api/runs?limit=0").status_code == 422
    assert client.get("/api/runs").json()["total"] == 0  # nothing was queued by the above


def test_sweeps_count_before_and_after(client):
    body = {"preset": "smoke", "grid": {"fusion": ["concat", "crfn"], "beta_init": [0.1, 0.3]}}
    dry = client.post("/api/sweeps", json={**body, "seeds": 2, "dry_run": True}).json()
    assert dry.pop("estimate")["timed"] == 0  # nothing finished here to time them by
    assert dry == {"ids": [], "count": 0, "sweep_id": None, "planned": 8, "dry_run": True}
    assert client.get("/api/runs").json()["total"] == 0
    done = client.post("/api/sweeps", json={**body, "seeds": 2}).json()
    assert done["planned"] == done["count"] == 8 and done["ids"] == list(range(1, 9))
    configs = [client.get(f"/api/runs/{i}").json()["config"] for i in done["ids"]]
    combos = {(c["fusion"], c["beta_init"], c["seed"]) for c in configs}
    assert len(combos) == 8 and {c["seed"] for c in configs} == {0, 1}
    # Each member is named by the values the grid and seeds gave it: they tell apart.
    names = {client.get(f"/api/runs/{i}").json()["name"] for i in done["ids"]}
    assert "smoke fusion=crfn beta_init=0.3 seed=1" in names and len(names) == 8
    r = client.post("/api/sweeps", json={"preset": "smoke", "grid": {"nope": [1, 2]}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "grid.nope"
    big = {"preset": "smoke", "grid": {"seed": list(range(1001))}}
    r = client.post("/api/sweeps", json=big)  # each value fine, the product too large: a 409
    assert r.status_code == 409 and "maximum" in r.json()["detail"]
    r = client.post("/api/sweeps", json={"preset": "smoke", "grid": {"beta_init": [0.1, -1]}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "grid.beta_init.1"
    r = client.post("/api/sweeps", json={"preset": "smoke", "grid": {"seed": []}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "grid.seed"
    assert client.get("/api/runs").json()["total"] == 8  # the bad sweeps queued nothing


def test_tags_notes_and_cancel(client):
    client.post("/api/runs", json={"preset": "smoke"})
    r = client.patch("/api/runs/1", json={"tags": ["crfn", "crfn", "paper"], "notes": "seed 0"})
    assert r.status_code == 200 and r.json()["tags"] == ["crfn", "paper"]
    assert r.json()["notes"] == "seed 0"
    assert client.patch("/api/runs/1", json={"config": {}}).status_code == 422
    r = client.post("/api/runs/1/cancel", json={})
    assert r.status_code == 200 and r.json()["status"] == "cancelled"


def test_metrics_downsampling_keeps_min_and_max(client, store: Store):
    (run,) = store.create_runs([preset_config("smoke")])
    values = [float(u % 7) for u in range(1, 10_001)]
    values[4321] = 100.0  # a spike
    values[8765] = -50.0
    rows = [(u, u * 16, "train/return", v) for u, v in zip(range(1, 10_001), values, strict=True)]
    store.add_points(run, rows + [(u, u * 16, "fusion/beta_v", 0.2) for u in range(1, 11)])
    assert client.get(f"/api/runs/{run}/metrics/keys").json() == ["fusion/beta_v", "train/return"]
    r = client.get(f"/api/runs/{run}/metrics", params={"keys": "train/return", "max_points": 500})
    (s,) = r.json()["series"]
    assert s["downsampled"] and s["count"] == 10_000 and len(s["x"]) <= 500
    assert max(s["y_max"]) == 100.0 and min(s["y_min"]) == -50.0
    assert s["x"] == sorted(s["x"]) and 1 <= s["x"][0] and s["x"][-1] <= 10_000
    r = client.get(
        f"/api/runs/{run}/metrics",
        params={"keys": "fusion/beta_v,train/return", "axis": "env_steps", "start": 32, "end": 80},
    )
    beta, ret = r.json()["series"]
    assert beta["x"] == [32, 48, 64, 80] and beta["y"] == [0.2] * 4 and not beta["downsampled"]
    assert ret["y"] == values[1:5]
    assert client.get(f"/api/runs/{run}/metrics?keys=").status_code == 422
    assert client.get(f"/api/runs/{run}/metrics?keys=a&axis=time").status_code == 422


def test_any_stored_key_is_fetched_with_key_once_per_key(client, store: Store):
    """A script or an imported TensorBoard log may name a metric with a comma or a space:
    `keys=a,b` cannot ask for it, `key=` (repeated) can, in the series, the live stream and the
    curves export; naming none or too many is a conflict, a NUL a bad request."""
    (run,) = store.create_runs([preset_config("smoke")])
    odd = ["Train/Episode Reward", "eval/spl, heard", " lead"]
    store.add_points(run, [(u, 16 * u, k, u + i) for u in (1, 2) for i, k in enumerate(odd)])
    store.add_points(run, [(1, 16, "loss", 9.0)])
    r = client.get(f"/api/runs/{run}/metrics", params={"keys": "loss", "key": odd})
    assert r.status_code == 200, r.text
    assert [s["key"] for s in r.json()["series"]] == ["loss", *odd]
    assert [s["y"] for s in r.json()["series"]] == [[9.0], [1, 2], [2, 3], [3, 4]]
    once = client.get(f"/api/runs/{run}/metrics", params={"keys": "loss", "key": ["loss"]})
    assert [s["key"] for s in once.json()["series"]] == ["loss"]  # a key named twice: once
    r = client.get(f"/api/runs/{run}/metrics")
    assert r.status_code == 409 and "key=" in r.json()["detail"]
    r = client.get(
        f"/api/runs/{run}/metrics", params={"keys": "loss", "key": [f"k{i}" for i in range(32)]}
    )
    assert r.status_code == 409 and "33 metric keys: at most 32" in r.json()["detail"]
    assert client.get(f"/api/runs/{run}/metrics", params={"key": "a\x00b"}).status_code == 422
    assert client.get(f"/api/runs/{run}/metrics", params={"key": "x" * 101}).status_code == 422
    # The curves figure draws the odd key (its CSV names it), and none still means val/spl.
    store.finish(run, "finished")
    csv = client.get("/api/export/figures/curves.csv", params={"runs": run, "key": odd[1]})
    assert csv.status_code == 200 and "eval/spl, heard" in csv.text, csv.text[:300]


def test_episodes_filters_and_side_by_side(client, store: Store):
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_episodes(a, [episode_row("7", 0.9), episode_row("8", 0.0)])
    store.add_episodes(a, [episode_row("7", 0.95, checkpoint=4)])
    store.add_episodes(a, [episode_row("7", 0.1, checkpoint=4, blank="audio")])
    store.add_episodes(b, [episode_row("7", 0.5, checkpoint=4)])
    page = client.get(f"/api/runs/{a}/episodes").json()
    assert page["total"] == 4 and page["items"][0]["trajectory"][1] == [0.75, 0.25, 0]
    assert client.get(f"/api/runs/{a}/episodes?checkpoint=2").json()["total"] == 2
    assert client.get(f"/api/runs/{a}/episodes?blank=audio").json()["total"] == 1
    assert client.get(f"/api/runs/{a}/episodes?blank=none").json()["total"] == 3
    assert client.get(f"/api/runs/{a}/episodes?limit=1&offset=1").json()["items"][0]["spl"] == 0.0
    # Newest first: the rows logged at the latest update lead, each evaluation in its order.
    store.add_episodes(
        a, [episode_row("9", 0.3, checkpoint=6), episode_row("10", 0.4, checkpoint=6)]
    )
    newest = client.get(f"/api/runs/{a}/episodes?order=newest").json()["items"]
    assert [(e["update"], e["episode_id"]) for e in newest][:2] == [(6, "9"), (6, "10")]
    assert [e["update"] for e in newest] == sorted((e["update"] for e in newest), reverse=True)
    logged = client.get(f"/api/runs/{a}/episodes").json()["items"]
    assert [e["id"] for e in logged] == sorted(e["id"] for e in logged)
    assert client.get(f"/api/runs/{a}/episodes?order=oldest").status_code == 422
    both = client.get("/api/episodes/compare", params={"runs": f"{a},{b}", "episode_id": "7"})
    got = both.json()
    assert got[str(a)]["spl"] == 0.95 and got[str(b)]["spl"] == 0.5  # latest, unprobed
    missing = client.get("/api/episodes/compare", params={"runs": f"{a}", "episode_id": "99"})
    assert missing.json() == {str(a): None}
    assert client.get("/api/episodes/compare?runs=x&episode_id=7").status_code == 422
    assert client.get("/api/episodes/compare?runs=555&episode_id=7").status_code == 404


def test_checkpoints_and_recording_stay_inside_the_runs_folder(client, store: Store, settings):
    a, b = store.create_runs([preset_config("smoke")] * 2)
    store.add_checkpoint(a, 2, 32, "x.pt", {"val/spl": 0.5, "val/sr": 0.6, "val/sna": 0.4})
    assert client.get(f"/api/runs/{a}/checkpoints").json()[0]["metrics"]["val/spl"] == 0.5
    assert client.get(f"/api/runs/{a}").json()["best_val_spl"] == 0.5
    assert client.get(f"/api/runs/{a}/recording.rrd").status_code == 404  # none yet
    rrd = settings.runs_dir / str(a) / "recording.rrd"
    rrd.parent.mkdir(parents=True)
    rrd.write_bytes(b"RRF2fake")
    store.set_paths(a, str(rrd.parent), str(rrd))
    r = client.get(f"/api/runs/{a}/recording.rrd")
    assert r.status_code == 200 and r.content == b"RRF2fake"
    outside = settings.runs_dir.parent / "secret.rrd"
    outside.write_bytes(b"no")
    store.set_paths(b, str(outside.parent), str(settings.runs_dir / ".." / "secret.rrd"))
    assert client.get(f"/api/runs/{b}/recording.rrd").status_code == 403


def test_a_token_guards_every_mutating_call(settings):
    guarded = dataclasses.replace(settings, token="s3cret")
    with TestClient(create_app(guarded)) as c:
        assert c.get("/api/health").json()["token_required"]
        assert c.post("/api/runs", json={"preset": "smoke"}).status_code == 401
        assert c.post("/api/sweeps", json={"preset": "smoke"}).status_code == 401
        bad = {"Authorization": "Bearer wrong"}
        assert c.post("/api/runs", json={"preset": "smoke"}, headers=bad).status_code == 401
        ok = {"Authorization": "Bearer s3cret"}
        assert c.post("/api/runs", json={"preset": "smoke"}, headers=ok).status_code == 201
        assert c.post("/api/runs/1/cancel", json={}).status_code == 401
        assert c.patch("/api/runs/1", json={"notes": "x"}).status_code == 401
        assert c.post("/api/runs/1/cancel", json={}, headers=ok).status_code == 200
        assert c.get("/api/runs").status_code == 200  # reading needs no token


def test_cross_site_forms_and_foreign_hosts_are_refused_and_change_nothing(settings):
    """What a web page on another site can send: a plain HTML form (no custom header, a form
    content type, the browser's Origin and Sec-Fetch-Site) and, after DNS rebinding, any
    request under its own host name. None of it reaches a route."""
    loopback = dataclasses.replace(settings, allowed_hosts=())
    with TestClient(create_app(loopback), base_url="http://127.0.0.1:8000") as c:
        (run,) = c.post("/api/runs", json={"preset": "smoke"}).json()["ids"]
        form = {"content-type": "application/x-www-form-urlencoded"}
        attempts = [
            ({**form, "origin": "https://evil.example", "sec-fetch-site": "cross-site"}, 403),
            ({**form, "origin": "https://evil.example"}, 403),  # an older browser: Origin only
            ({"content-type": "text/plain"}, 415),  # no Origin at all: still not JSON
            ({}, 415),  # body-less, no content type
        ]
        for headers, status in attempts:
            r = c.post(f"/api/runs/{run}/cancel", content=b"x=1", headers=headers)
            assert r.status_code == status, (headers, r.text)
            assert c.post(f"/api/runs/{run}/rerun", headers=headers).status_code == status
        foreign = {"host": "attacker.example"}
        rebound = c.post("/api/runs", json={"preset": "smoke"}, headers=foreign)
        assert rebound.status_code == 400 and "attacker.example" in rebound.json()["detail"]
        assert c.get("/api/runs", headers=foreign).status_code == 400
        # Nothing changed: one run, still queued, no cancel requested.
        runs = c.get("/api/runs").json()
        assert runs["total"] == 1 and runs["items"][0]["status"] == "queued"
        assert not c.get(f"/api/runs/{run}").json()["cancel_requested"]
        # The dashboard's own calls (same origin, JSON) and other clients' (custom header) pass.
        same = {"origin": "http://127.0.0.1:8000", "sec-fetch-site": "same-origin"}
        assert c.post(f"/api/runs/{run}/cancel", json={}, headers=same).status_code == 200
        r = c.patch(f"/api/runs/{run}", content=b"", headers={"x-avnav-client": "cli"})
        assert r.status_code == 422  # reached the route (an empty body is not a patch)
    # Extra names a server answers come from AVNAV_ALLOWED_HOSTS (a port there is ignored).
    named = dataclasses.replace(settings, allowed_hosts=("lab.example:8000",))
    with TestClient(create_app(named), base_url="http://lab.example") as c:
        assert c.get("/api/health").status_code == 200


def test_serving_beyond_loopback_needs_a_token(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "AVNAV_TOKEN"}
    env["AVNAV_DATABASE_URL"] = f"sqlite:///{tmp_path / 'x.db'}"
    r = subprocess.run(
        [sys.executable, "-m", "backend", "serve", "--host", "0.0.0.0"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and "needs AVNAV_TOKEN" in r.stderr


def test_long_series_come_from_rollups_with_an_exact_envelope(client, store: Store):
    """100,000 points (past the raw limit): count, spikes and range edges stay exact."""
    import numpy as np

    (run,) = store.create_runs([preset_config("smoke")])
    n = 100_000
    values = np.sin(np.arange(1, n + 1) / 500.0)
    values[[10, 50_000, 77_777]] = [9.0, -9.0, 5.0]
    for lo in range(0, n, 25_000):
        store.add_points(
            run,
            [(u + 1, 16 * (u + 1), "loss/value", float(values[u])) for u in range(lo, lo + 25_000)],
        )
    got = client.get(f"/api/runs/{run}/metrics?keys=loss/value&max_points=1000").json()["series"][0]
    assert got["downsampled"] and got["count"] == n and len(got["x"]) <= 500
    assert max(got["y_max"]) == 9.0 and min(got["y_min"]) == -9.0
    assert np.mean(got["y"]) == pytest.approx(values.mean(), abs=0.01)
    # A range that cuts rollup buckets at both ends: the envelope of exactly those points.
    params = {"keys": "loss/value", "start": 30_001, "end": 77_770, "max_points": 200}
    part = client.get(f"/api/runs/{run}/metrics", params=params).json()["series"][0]
    inside = values[30_000:77_770]
    assert part["count"] == len(inside)
    assert max(part["y_max"]) == inside.max() and min(part["y_min"]) == -9.0
    assert part["x"][0] >= 30_001 and part["x"][-1] <= 77_770
    coarse = client.get(f"/api/runs/{run}/metrics", params={**params, "max_points": 40}).json()
    (coarse,) = coarse["series"]  # 1,024-update rollups, cut at both ends
    assert coarse["count"] == len(inside) and len(coarse["x"]) <= 20
    assert max(coarse["y_max"]) == inside.max() and min(coarse["y_min"]) == -9.0
    # A resume from update 60,000 forgets the rest, rollups included.
    store.truncate_after(run, 60_000)
    after = client.get(f"/api/runs/{run}/metrics?keys=loss/value&max_points=1000").json()
    assert after["series"][0]["count"] == 60_000 and max(after["series"][0]["y_max"]) == 9.0
    assert max(after["series"][0]["x"]) <= 60_000


def read_sse(client, url, **kw) -> list[tuple[str, str, object]]:
    import json

    events, fields = [], {}
    with client.stream("GET", url, **kw) as r:
        assert r.status_code == 200
        for line in r.iter_lines():
            if line == "":
                if "data" in fields:
                    events.append(
                        (fields.get("event"), fields.get("id"), json.loads(fields["data"]))
                    )
                fields = {}
            elif not line.startswith(":"):
                name, _, value = line.partition(":")
                fields[name] = value.removeprefix(" ")
    return events


def test_a_running_run_s_progress_events_carry_its_trainer_s_eta(client, store: Store):
    (run,) = store.create_runs([preset_config("smoke")])
    assert store.claim("w1").id == run
    assert client.get(f"/api/runs/{run}").json()["eta_seconds"] is None  # nothing measured
    left = 1234.5  # as trainer/time_left.py measured it: training, val checks, final test
    store.heartbeat(run, "w1", update=2, env_steps=32, progress=0.1, fps=8.0, eta_seconds=left)
    assert client.get(f"/api/runs/{run}").json()["eta_seconds"] == pytest.approx(left)
    (listed,) = client.get("/api/runs").json()["items"]
    assert listed["eta_seconds"] == pytest.approx(left)
    client.app.state.closing.set()  # a live stream then ends after its first events
    try:
        (progress,) = read_sse(client, f"/api/runs/{run}/events", params={"after": "0.0.running"})
    finally:
        client.app.state.closing.clear()
    assert progress[0] == "progress" and progress[2]["update"] == 2
    assert progress[2]["eta_seconds"] == pytest.approx(left)
    # What it is doing: set by the heartbeat, sent with progress, cleared when it stops.
    assert client.get(f"/api/runs/{run}").json()["phase"] == "starting"  # claimed
    store.heartbeat(run, "w1", phase="val check of update 2")
    assert client.get(f"/api/runs/{run}").json()["phase"] == "val check of update 2"
    client.app.state.closing.set()
    try:
        (event,) = read_sse(client, f"/api/runs/{run}/events", params={"after": "0.0.running"})
    finally:
        client.app.state.closing.clear()
    assert event[2]["phase"] == "val check of update 2"
    store.finish(run, "finished", update=2)
    stopped = client.get(f"/api/runs/{run}").json()
    assert stopped["phase"] is None and stopped["eta_seconds"] is None
    assert store.get_run(run).eta_seconds is None  # cleared, not only hidden


def test_streams_resume_after_a_cursor_and_filter(client, store: Store):
    (run,) = store.create_runs([preset_config("smoke")])
    store.add_points(
        run, [(u, 16 * u, k, 0.1 * u) for u in (1, 2) for k in ("fusion/beta_v", "loss/value")]
    )
    store.add_episodes(run, [episode_row("1", 0.5), episode_row("2", 0.0, kind="train")])
    store.finish(run, "finished", update=2, env_steps=32, progress=1.0)
    events = read_sse(client, f"/api/runs/{run}/events")
    assert [e for e, _, _ in events] == ["status", "points", "episode", "episode", "end"]
    metrics = client.get(f"/api/runs/{run}/metrics?keys=loss/value").json()
    store.add_points(run, [(3, 48, "fusion/beta_v", 0.3), (3, 48, "loss/value", 0.3)])
    after = f"{metrics['last_point_id']}.0.finished"
    assert metrics["cursor"] == f"{metrics['last_point_id']}.2."  # two episodes were stored
    rest = read_sse(
        client,
        f"/api/runs/{run}/events",
        params={"after": after, "keys": "fusion/beta_v", "episodes": "eval"},
    )
    assert [e for e, _, _ in rest] == ["progress", "points", "episode", "end"]  # had status
    assert rest[0][2]["update"] == 2
    assert rest[1][2] == [{"key": "fusion/beta_v", "update": 3, "env_steps": 48, "value": 0.3}]
    assert rest[2][2]["kind"] == "eval"
    # `key` filters as `keys` does, for any key (here one with a space, next to keys=).
    store.add_points(run, [(3, 48, "eval/spl heard", 0.7)])
    params = {"after": after, "keys": "loss/value", "key": "eval/spl heard"}
    odd = read_sse(client, f"/api/runs/{run}/events", params=params)
    (points,) = [d for e, _, d in odd if e == "points"]
    assert sorted((p["key"], p["value"]) for p in points) == [
        ("eval/spl heard", 0.7), ("loss/value", 0.3)
    ]  # fmt: skip
    # A cursor beyond the database's 64-bit ids is refused up front, not an OverflowError.
    huge = client.get(f"/api/runs/{run}/events", params={"after": f"{10**23}.0.x"})
    assert huge.status_code == 422 and "after: String should match" in huge.json()["detail"]
    assert client.get(f"/api/runs/{run}/events?after=x.y").status_code == 422


def test_several_runs_in_one_request(client, store: Store):
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", seed=1)])
    store.add_points(a, [(1, 16, "train/return", 0.1), (1, 16, "loss/value", 0.2)])
    store.add_points(b, [(1, 16, "fusion/beta_v", 0.2)])
    r = client.get("/api/runs/batch", params={"ids": f"{b},{a},999,{b}"})
    assert r.status_code == 200
    body = r.json()
    assert [x["id"] for x in body["runs"]] == [b, a] and body["missing"] == [999]
    assert body["runs"][0] == client.get(f"/api/runs/{b}").json()  # each as GET /api/runs/{id}
    assert body["keys"] == ["fusion/beta_v", "loss/value", "train/return"]
    for bad in ("x", "", ",".join(map(str, range(201))), "-1"):
        assert client.get("/api/runs/batch", params={"ids": bad}).status_code == 422, bad


def test_a_scene_s_floor_plan_for_the_maps(client, store: Store):
    from trainer.sim import resolve_dataset
    from trainer.sim.topdown import OBSTACLE, floor_plan

    (run,) = store.create_runs([preset_config("smoke")])
    data = resolve_dataset(store.get_run(run).dataset)
    scene_id = data.scene_ids("val")[0]
    r = client.get(f"/api/runs/{run}/scenes/{scene_id}/plan")
    assert r.status_code == 200, r.text
    plan = r.json()
    want = floor_plan(data.scene(scene_id))
    assert plan["scene_id"] == scene_id and plan["bounds"] == list(data.scene(scene_id).bounds)
    for layer in ("free", "walls", "furniture", "doors"):
        assert plan[layer] == [list(rect) for rect in want[layer]], layer
    assert plan["walls"] and plan["colours"]["walls"] == "#{:02x}{:02x}{:02x}".format(*OBSTACLE)
    missing = client.get(f"/api/runs/{run}/scenes/{scene_id}9999/plan")
    assert missing.status_code == 404 and "no floor plan" in missing.json()["detail"]
    assert client.get(f"/api/runs/{run}/scenes/a%20b/plan").status_code == 422
    assert client.get(f"/api/runs/999/scenes/{scene_id}/plan").status_code == 404


def test_an_episode_step_s_depth_frame_and_spectrogram(client, store: Store):
    import io

    import numpy as np
    from PIL import Image

    from trainer.sim import resolve_dataset

    ds = resolve_dataset("tiny")
    ep = ds.episodes("val", "heard")[0]
    graph = ds.scene(ep.scene_id).graph
    start = graph.positions[ep.start]
    far = graph.positions[int(np.argmax(graph.hops[ep.goal]))]
    trajectory = [[*start, 90 * ep.heading], [*far, 90 * ep.heading]]
    (run,) = store.create_runs([preset_config("smoke")])
    row = episode_row(ep.episode_id, 0.0, scene_id=ep.scene_id, trajectory=trajectory)
    store.add_episodes(run, [row, {**row, "episode_id": "train-7", "kind": "train"}])
    val_id, train_id = (e["id"] for e in client.get(f"/api/runs/{run}/episodes").json()["items"])
    images = []
    for t in (0, 1):
        r = client.get(f"/api/runs/{run}/episodes/{val_id}/frame.png", params={"t": t})
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        images.append(np.asarray(Image.open(io.BytesIO(r.content)).convert("L"), dtype=float))
    assert images[0].shape[0] == 256 and images[0].shape[1] > 256 + 8  # depth | both ears
    assert images[0][:, :256].std() > 1  # a rendered room, not a blank
    assert np.abs(images[0] - images[1]).mean() > 1  # another place looks and sounds different
    r = client.get(f"/api/runs/{run}/episodes/{val_id}/frame.png", params={"t": 5})
    assert r.status_code == 404 and "steps 0..1" in r.json()["detail"]  # it has no step 5
    assert client.get(f"/api/runs/{run}/episodes/{train_id}/frame.png").status_code == 404
    assert client.get(f"/api/runs/{run}/episodes/999/frame.png").status_code == 404


def test_an_episode_step_s_binaural_audio_as_the_geometry_says(client, store: Store):
    """The WAV of a step is 1 s of stereo at the dataset's rate; with the sounding goal 1-2 m
    to one side, that ear is the louder, and turning round swaps the ears."""
    import io
    import wave

    import numpy as np

    from trainer.sim import resolve_dataset

    ds = resolve_dataset("tiny")
    ep = ds.episodes("val", "heard")[0]
    pos = ds.scene(ep.scene_id).graph.positions
    goal = pos[ep.goal]
    west = (np.abs(pos[:, 1] - goal[1]) < 1e-6) & (goal[0] - pos[:, 0] >= 1.0)
    nearest = int(np.flatnonzero(west)[np.argmin(goal[0] - pos[west, 0])])  # 1-1.5 m here
    x, y = pos[nearest]
    # Heading 180 faces -y, so the goal (east, +x) is on the left; heading 0 faces +y: right.
    trajectory = [[x, y, 180.0], [x, y, 0.0]]
    (run,) = store.create_runs([preset_config("smoke")])
    row = episode_row(ep.episode_id, 0.0, scene_id=ep.scene_id, trajectory=trajectory)
    store.add_episodes(run, [row, {**row, "episode_id": "train-7", "kind": "train"}])
    val_id, train_id = (e["id"] for e in client.get(f"/api/runs/{run}/episodes").json()["items"])
    ears = []
    for t in (0, 1):
        r = client.get(f"/api/runs/{run}/episodes/{val_id}/audio.wav", params={"t": t})
        assert r.status_code == 200 and r.headers["content-type"] == "audio/wav"
        with wave.open(io.BytesIO(r.content)) as w:
            assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (2, 2, ds.fs)
            assert w.getnframes() == ds.fs  # 1 s, as the spectrogram's audio
            pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").reshape(-1, 2)
        ears.append(np.sqrt((pcm.astype(float) ** 2).mean(axis=0)))  # RMS (left, right)
    (left0, right0), (left1, right1) = ears
    assert left0 > 1.3 * right0 and right1 > 1.3 * left1, ears
    assert abs(left0 - right1) < 0.02 * left0  # the same place turned round: ears swapped
    assert client.get(f"/api/runs/{run}/episodes/{val_id}/audio.wav?t=2").status_code == 404
    assert client.get(f"/api/runs/{run}/episodes/{train_id}/audio.wav").status_code == 404


def test_tags_are_bounded_and_found_in_any_script(client):
    r = client.post("/api/runs", json={"preset": "smoke", "tags": ["réseau", "ablation"]})
    assert r.status_code == 201
    (run,) = r.json()["ids"]
    assert client.get("/api/runs", params={"tag": "réseau"}).json()["total"] == 1
    assert client.get("/api/runs", params={"tag": "résea"}).json()["total"] == 0
    # Spaces around a tag are refused, not stripped: a tag of spaces passes no minLength.
    for tags, what in ((["x" * 65], "at most 64"), ([f"t{i}" for i in range(21)], "at most 20"),
                       ([""], "at least 1"), (["  "], "match pattern"),
                       (["x" * 64 + " "], "at most 64")):  # fmt: skip
        bad = client.post("/api/runs", json={"preset": "smoke", "tags": tags})
        assert bad.status_code == 422 and what in bad.text, bad.text
        assert client.patch(f"/api/runs/{run}", json={"tags": tags}).status_code == 422
    assert client.get("/api/runs").json()["total"] == 1  # nothing queued by the refusals


def test_non_finite_and_huge_config_values_are_refused(client):
    # Raw JSON text: 1e309 and Infinity parse to inf, which a client could send.
    for field, value in (("entropy_coef", "1e309"), ("cpus", "Infinity"), ("lr", "NaN"),
                         ("seed", str(2**70)), ("num_updates", str(10**12))):  # fmt: skip
        body = '{"preset": "smoke", "config": {"' + field + '": ' + value + "}}"
        r = client.post("/api/runs", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422, (field, r.status_code, r.text)
        assert field in r.text
    r = client.post("/api/sweeps", json={"preset": "smoke", "grid": {"seed": [2**70]},
                                         "dry_run": True})  # fmt: skip
    assert r.status_code == 422 and "seed" in r.text
    assert client.get("/api/runs").json()["total"] == 0


def test_resume_archive_and_delete(client, store: Store, settings):
    a, b, c = store.create_runs([preset_config("smoke", seed=s) for s in range(3)])
    store.finish(a, "failed", error="boom")
    store.finish(b, "cancelled")
    store.add_points(b, [(1, 16, "train/return", 0.5)])
    store.add_episodes(b, [episode_row("1", 0.5)])
    # Resume: failed and cancelled runs go back in the queue; others are a 409.
    r = client.post(f"/api/runs/{a}/resume", json={})
    assert r.status_code == 200 and r.json()["status"] == "queued" and r.json()["error"] is None
    assert client.post(f"/api/runs/{c}/resume", json={}).status_code == 409  # still queued
    assert client.post("/api/runs/99/resume", json={}).status_code == 404
    # Archive: hidden from the list, listed under archived=true, shown again with undo.
    assert client.post(f"/api/runs/{b}/archive", json={}).json()["archived_at"] is not None
    assert [r["id"] for r in client.get("/api/runs").json()["items"]] == [c, a]
    assert [r["id"] for r in client.get("/api/runs?archived=true").json()["items"]] == [b]
    client.post(f"/api/runs/{b}/archive?undo=true", json={})
    assert client.get("/api/runs").json()["total"] == 3
    # Delete: the id repeated, not while queued or running, then rows and folder are gone.
    folder = settings.runs_dir / f"run-{b}"
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("{}\n")
    store.set_paths(b, str(folder), str(folder / "recording.rrd"))
    hdr = {"x-avnav-client": "test"}  # a DELETE has no body to be JSON
    assert client.delete(f"/api/runs/{b}?confirm={a}", headers=hdr).status_code == 409
    assert client.delete(f"/api/runs/{c}?confirm={c}", headers=hdr).status_code == 409
    r = client.delete(f"/api/runs/{b}?confirm={b}", headers=hdr)
    assert r.status_code == 200 and r.json()["run_folder_removed"] == str(folder.resolve())
    assert not folder.exists() and client.get(f"/api/runs/{b}").status_code == 404
    assert store.series(b, "train/return") == [] and store.episodes(b) == []
    assert client.get("/api/runs").json()["total"] == 2
    # A run folder planted outside the runs folder is never removed.
    outside = settings.runs_dir.parent / "precious"
    outside.mkdir()
    store.finish(a, "failed")
    store.set_paths(a, str(outside), str(outside / "x.rrd"))
    r = client.delete(f"/api/runs/{a}?confirm={a}", headers=hdr)
    assert r.json()["run_folder_removed"] is None
    assert outside.is_dir()


def test_run_and_episode_bodies_follow_their_one_declaration(client, store: Store):
    """The run list's columns, a bundle's run fields and the episode body are derived, not
    listed: a column or record field added once shows in each of them."""
    from backend.api.schemas import COMPUTED, SUMMARY_COLUMNS, EpisodeOut, RunOut
    from backend.bundles import LOCAL, RUN_FIELDS
    from backend.models import Episode, Run
    from trainer.tracking import EPISODE_FIELDS

    columns = {c.name for c in Run.__table__.columns}
    assert set(SUMMARY_COLUMNS) <= columns and set(RunOut.model_fields) == {
        *SUMMARY_COLUMNS,
        *COMPUTED,
    }
    assert set(RUN_FIELDS) == columns - set(LOCAL) and "best_val_spl" in RUN_FIELDS
    assert {c.name for c in Episode.__table__.columns} == {
        "id", "run_id", "kind", "update", "env_steps", *EPISODE_FIELDS
    }  # fmt: skip
    assert set(EpisodeOut.model_fields) == {c.name for c in Episode.__table__.columns}
    (run,) = store.create_runs([preset_config("smoke")], name="r")
    store.add_episodes(run, [episode_row("0", 0.5, collisions=3)])
    (item,) = client.get(f"/api/runs/{run}/episodes").json()["items"]
    assert set(item) == set(EpisodeOut.model_fields) and item["collisions"] == 3
    listed = client.get("/api/runs").json()["items"][0]
    assert set(listed) == {*RunOut.model_fields, "fields"}  # fields: as asked for, null here
    assert listed["created_at"].endswith("+00:00")


def test_the_metric_catalog_describes_every_key_and_the_first_layouts(client):
    from trainer.tracking import METRICS

    catalog = client.get("/api/metrics").json()
    described = {m["key"]: m["description"] for m in catalog["metrics"]}
    assert described == METRICS and all(described.values())
    assert "fusion/beta_v" in described and "probe/audio/spl" in described
    assert set(catalog["run_panels"]) <= set(described) and "train/return" in catalog["run_panels"]
    assert set(catalog["compare_keys"]) <= set(described)


def test_a_run_s_log_its_tail_and_what_came_after(client, store: Store, settings):
    (run,) = store.create_runs([preset_config("smoke")], name="r")
    assert client.get(f"/api/runs/{run}/log").json() == {
        "text": "", "start": 0, "end": 0, "exists": False
    }  # fmt: skip
    folder = settings.runs_dir / f"run-{run}"
    folder.mkdir(parents=True)
    store.set_paths(run, str(folder), str(folder / "recording.rrd"))
    log = folder / "worker.log"
    log.write_text("12:00:00 training\n" + "x" * 70_000 + "\n12:01:00 val at update 5: SPL 9 %\n")
    tail = client.get(f"/api/runs/{run}/log").json()
    size = log.stat().st_size
    assert tail["exists"] and tail["end"] == size and tail["start"] == size - 64 * 1024
    assert tail["text"].endswith("val at update 5: SPL 9 %\n") and "training" not in tail["text"]
    with open(log, "a") as f:
        f.write("12:02:00 checkpoint at update 5\n")
    more = client.get(f"/api/runs/{run}/log", params={"offset": tail["end"]}).json()
    assert more["text"] == "12:02:00 checkpoint at update 5\n" and more["start"] == size
    assert (
        client.get(f"/api/runs/{run}/log", params={"offset": 0})
        .json()["text"]
        .startswith("12:00:00 training")
    )
    assert client.get(f"/api/runs/{run}/log", params={"offset": -2}).status_code == 422
    store.set_paths(run, "/etc", "/etc/x.rrd")  # a folder planted in the database
    assert client.get(f"/api/runs/{run}/log").status_code == 403
    assert client.get("/api/runs/999/log").status_code == 404


def test_the_run_list_sends_the_config_fields_asked_for(client, store: Store):
    store.create_runs([preset_config("smoke", lr=1e-3), preset_config("smoke", fusion="concat")])
    items = client.get("/api/runs", params={"fields": "lr,fusion,beta_init"}).json()["items"]
    assert [i["fields"] for i in items] == [
        {"lr": 0.00025, "fusion": "concat", "beta_init": 0.2},
        {"lr": 0.001, "fusion": "crfn", "beta_init": 0.2},
    ]
    assert client.get("/api/runs").json()["items"][0]["fields"] is None  # only when asked
    bad = client.get("/api/runs", params={"fields": "lr,learning_rate"})
    assert bad.status_code == 422 and "learning_rate" in bad.json()["detail"]


def test_text_a_postgres_column_cannot_hold_is_a_422_naming_the_field(client):
    """A NUL character (JSON's "\\u0000") or a dataset past its column's 300 characters: Postgres
    refuses them as the run is written (a 503, "database unreachable"); here they are a 422."""
    (run,) = client.post("/api/runs", json={"preset": "smoke"}).json()["ids"]
    long = "d" * 300
    cases = [
        ("post", "/api/runs", {"preset": "smoke", "name": "a\x00b"}, "name"),
        ("post", "/api/runs", {"preset": "smoke", "tags": ["a\x00b"]}, "tags.0"),
        ("post", "/api/runs", {"preset": "smoke", "config": {"dataset": "soundspaces:a\x00"}},
         "config.dataset"),
        ("post", "/api/runs", {"preset": "smoke", "config": {"dataset": f"soundspaces:{long}"}},
         "config.dataset"),
        ("patch", f"/api/runs/{run}", {"notes": "x\x00"}, "notes"),
    ]  # fmt: skip
    for method, path, body, field in cases:
        r = getattr(client, method)(path, json=body)
        assert r.status_code == 422, (body, r.text)
        assert field in [p["field"] for p in r.json()["problems"]], (body, r.json())
    assert client.get("/api/runs").json()["total"] == 1
