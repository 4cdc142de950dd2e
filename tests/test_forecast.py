"""The queue's forecast: queued runs timed by the finished runs that did the same work, laid
onto the live workers' slots (backend/forecast.py), served by GET /api/queue and printed by
`avnav runs`."""

import json
from datetime import timedelta

import pytest
from conftest import finished_like
from sqlalchemy import update

from backend.cli import main
from backend.forecast import RECENT, Active, Durations, Expected, forecast, plan
from backend.models import Run
from backend.store import Store, utcnow
from trainer.presets import preset_config

BASE = preset_config("smoke").model_dump()
HOUR = Expected(3600.0, 3)


def config(**fields) -> dict:
    return {**BASE, **fields}


def test_a_run_is_timed_by_the_finished_runs_that_did_the_same_work():
    timings = Durations([
        (config(seed=0), 100.0),
        (config(seed=1, fusion="concat", sounds="unheard", lr=0.1), 300.0),  # the same work
        (config(seed=0, num_updates=BASE["num_updates"] * 2), 5000.0),  # twice the updates
        (config(seed=0, test_draws=BASE["test_draws"] + 2), 7000.0),  # more evaluation
        (config(seed=0, precision="bf16"), 60.0),  # another precision
        (config(seed=0, device="cuda"), 10.0),  # another device setting
    ])  # fmt: skip
    assert timings.expected(config(seed=7, fusion="concat-ln")) == Expected(200.0, 2)
    assert timings.expected(config(num_updates=BASE["num_updates"] * 2)) == Expected(5000.0, 1)
    assert timings.expected(config(device="cuda")) == Expected(10.0, 1)
    assert timings.expected(config(num_envs=BASE["num_envs"] + 1)) == Expected()
    assert Durations([]).expected(config()) == Expected()


def test_precision_auto_matches_what_runs_trained_in_and_the_latest_runs_count():
    # Finished runs hold the precision they trained in; a queued "auto" matches any of them.
    finished = [(config(precision="fp32", seed=s), 10.0 * (s + 1)) for s in range(RECENT + 3)]
    finished.append((config(precision="bf16"), 1000.0))
    timings = Durations(finished)
    # The median of the latest RECENT (the machine changes from day to day): 50..80 and 1000.
    assert timings.expected(config(precision="auto")) == Expected(70.0, RECENT)
    assert timings.expected(config(precision="fp32")) == Expected(60.0, RECENT)
    assert timings.expected(config(precision="bf16")) == Expected(1000.0, 1)


def test_waiting_runs_take_the_slot_that_frees_first():
    runs = [
        Active(1, "running", HOUR, 0.8, eta=600.0, on_slot=True),
        Active(2, "running", HOUR, 0.25, on_slot=True),  # no ETA yet: 3/4 of its hour left
        Active(3, "queued", HOUR),
        Active(4, "queued", Expected(60.0, 1)),
        Active(5, "queued", HOUR, progress=0.5),  # queued again: resumes halfway
    ]
    got = plan(runs, slots=2)
    ends = {r.id: (r.starts_in, r.done_in) for r in got.runs}
    assert ends[1] == (0.0, 600.0) and ends[2] == (0.0, 2700.0)
    assert ends[3] == (600.0, 4200.0)  # run 1's slot frees first
    assert ends[4] == (2700.0, 2760.0)  # then run 2's
    assert ends[5] == (2760.0, 4560.0)
    assert got.done_in == 4560.0
    assert got.work_seconds == pytest.approx(600 + 2700 + 3600 + 60 + 1800)


def test_one_slot_runs_them_in_turn_and_a_run_of_unknown_length_holds_its_slot():
    runs = [Active(1, "queued", HOUR), Active(2, "queued", Expected()), Active(3, "queued", HOUR)]
    got = plan(runs, slots=1)
    assert [(r.starts_in, r.done_in) for r in got.runs] == [
        (0.0, 3600.0), (3600.0, None), (None, None),
    ]  # fmt: skip
    assert got.done_in is None and got.work_seconds is None
    two = plan(runs, slots=2)
    assert [(r.starts_in, r.done_in) for r in two.runs] == [
        (0.0, 3600.0), (0.0, None), (3600.0, 7200.0),
    ]  # fmt: skip


def test_more_running_runs_than_slots_and_no_worker_at_all():
    # A worker's --max-parallel lowered under its runs: each running run still frees a slot.
    running = [Active(i, "running", HOUR, eta=100.0 * i, on_slot=True) for i in (1, 2)]
    got = plan([*running, Active(3, "queued", HOUR)], slots=1)
    assert [(r.starts_in, r.done_in) for r in got.runs][2] == (100.0, 3700.0)
    # No worker alive: nothing starts, but the queue's running time is known.
    idle = plan([Active(1, "queued", HOUR), Active(2, "queued", HOUR)], slots=0)
    assert [(r.starts_in, r.done_in) for r in idle.runs] == [(None, None), (None, None)]
    assert idle.done_in is None and idle.work_seconds == 7200.0
    assert plan([], slots=1).done_in == 0.0  # nothing queued: done now


def test_a_dead_worker_s_run_waits_its_turn_and_a_cancelled_one_is_done(store_only):
    store = store_only
    finished_like(store, [1000.0])
    dead, cancelling, dead_cancelled, queued = store.create_runs(
        [preset_config("smoke", seed=s) for s in (5, 6, 7, 8)]
    )
    for run in (dead, cancelling, dead_cancelled):
        assert store.claim("w1").id == run
        store.heartbeat(run, "w1", eta_seconds=500.0, progress=0.5)
    store.request_cancel(cancelling)
    store.request_cancel(dead_cancelled)
    with store.write() as s:  # two runs' worker died: they last beat an hour ago
        s.execute(
            update(Run)
            .where(Run.id.in_((dead, dead_cancelled)))
            .values(heartbeat_at=utcnow() - timedelta(hours=1))
        )
    store.worker_alive("w2", max_parallel=1)
    got = {r.id: (r.starts_in, r.done_in) for r in forecast(store, heartbeat_timeout=60).runs}
    # The cancelled run frees its slot now; the dead one resumes halfway, then the queued one;
    # the dead one asked to cancel will be marked cancelled: it trains no more.
    assert got[cancelling] == (0.0, 0.0)
    assert got[dead] == (0.0, 500.0) and got[queued] == (500.0, 1500.0)
    assert dead_cancelled not in got
    assert store.requeue_stale(60) == [dead]  # as the worker will do
    assert store.get_run(dead_cancelled).status == "cancelled"


def test_a_resumed_run_is_timed_by_what_it_trained_not_by_its_wait(store_only):
    """`avnav resume` starts a run's attempts anew, days after it failed: the seconds its
    attempts trained time the queue, not its start to end."""
    store = store_only
    run, later = store.create_runs([preset_config("smoke", seed=s) for s in (0, 1)])
    assert store.claim("w1").id == run
    store.heartbeat(run, "w1", trained_seconds=400.0)
    store.finish(run, "failed", error="killed", trained_seconds=600.0)
    with store.write() as s:  # it failed two days ago
        s.execute(update(Run).where(Run.id == run).values(started_at=utcnow() - timedelta(days=2)))
    store.resume(run)
    assert store.claim("w1").id == run
    store.finish(run, "finished", progress=1.0, trained_seconds=900.0)
    assert store.get_run(run).attempts == 1  # resume started its attempts anew
    store.worker_alive("w1", max_parallel=1)
    (queued,) = [r for r in forecast(store, heartbeat_timeout=60).runs if r.id == later]
    assert queued.expected == Expected(900.0, 1) and queued.done_in == 900.0


def test_a_study_s_queued_runs_are_timed_by_its_first_run_still_training(client, store: Store):
    """Six runs of one work queued at once: none has finished, but the first one training
    projects its duration (what it trained plus its ETA), and that times the others."""
    first, second, third, other = store.create_runs(
        [preset_config("smoke", seed=s) for s in (0, 1, 2)]
        + [preset_config("smoke", num_updates=7)]  # another work: nothing to time it by
    )
    assert store.claim("w1").id == first
    store.heartbeat(first, "w1", trained_seconds=600.0, eta_seconds=1800.0, progress=0.25)
    store.worker_alive("w1", max_parallel=1)
    got = {r.id: r for r in forecast(store, heartbeat_timeout=60).runs}
    assert got[second].expected == Expected(2400.0, 1, projected=True)
    assert (got[second].starts_in, got[second].done_in) == (1800.0, 4200.0)
    assert got[third].done_in == 6600.0 and got[other].expected == Expected()
    queued = {r["id"]: r for r in client.get("/api/queue").json()["runs"]}
    assert queued[second]["expected_projected"] is True and queued[second]["expected_from"] == 1
    assert queued[other]["expected_seconds"] is None and not queued[other]["expected_projected"]
    # Once a run of that work has finished, what it took times the others, not the projection.
    finished_like(store, [1000.0])
    got = {r.id: r for r in forecast(store, heartbeat_timeout=60).runs}
    assert got[second].expected == Expected(1000.0, 1)


@pytest.fixture
def store_only(settings):
    from backend.settings import load_settings

    return Store(load_settings().database_url)


def test_the_api_and_the_cli_say_when_the_queue_is_done(client, store: Store, capsys):
    finished_like(store, [1000.0, 1200.0, 1400.0])
    # A run imported from a bundle trained elsewhere: it times nothing here.
    finished_like(store, [50.0])
    with store.write() as s:
        s.execute(update(Run).where(Run.id == 4).values(run_dir=None, trained_seconds=0))

    running, a, b = store.create_runs([preset_config("smoke", seed=s) for s in (7, 8, 9)])
    assert store.claim("w1").id == running
    store.heartbeat(running, "w1", progress=0.5, eta_seconds=300.0)
    body = client.get("/api/queue").json()
    # No worker alive: the queue waits, but each run's duration is known.
    assert body["slots"] == 0 and body["done_in_seconds"] is None
    assert body["work_seconds"] == pytest.approx(300 + 2 * 1200)  # the running run: its ETA
    by_id = {r["id"]: r for r in body["runs"]}
    assert list(by_id) == [running, a, b]
    assert by_id[a] == {
        "id": a, "status": "queued", "expected_seconds": pytest.approx(1200.0),
        "expected_from": 3, "expected_projected": False, "starts_in_seconds": None,
        "done_in_seconds": None,
    }  # fmt: skip

    store.worker_alive("w1", max_parallel=1)
    body = client.get("/api/queue").json()
    by_id = {r["id"]: r for r in body["runs"]}
    assert body["slots"] == 1
    assert by_id[running]["done_in_seconds"] == pytest.approx(300.0)  # its own ETA
    assert by_id[a]["starts_in_seconds"] == pytest.approx(300.0)
    assert by_id[b]["done_in_seconds"] == pytest.approx(300 + 2 * 1200)
    assert body["done_in_seconds"] == pytest.approx(2700.0)

    assert main(["runs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-2].endswith("(starts in ~25m 0s, done in ~45m 0s)"), lines
    assert lines[-1].startswith("2 runs queued: all done in ~45m 0s (about ")
    assert lines[-1].endswith(") on 1 worker slot")
    assert main(["runs", "--status", "finished"]) == 0
    assert "queued" not in capsys.readouterr().out  # no forecast under a list of finished runs

    store.worker_gone("w1")
    assert main(["runs"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "2 runs queued (~45m 0s of running); no worker is alive to take them"
        " (start one: avnav worker)"
    )


def test_a_sweep_s_dry_run_says_how_long_its_runs_should_take(client, store: Store):
    finished_like(store, [1000.0, 1200.0, 1400.0])
    (ahead,) = store.create_runs([preset_config("smoke", seed=9)])
    store.worker_alive("w1", max_parallel=1)
    grid = {"num_updates": [BASE["num_updates"], BASE["num_updates"] + 1]}
    body = {"preset": "smoke", "grid": grid, "seeds": 2, "dry_run": True}
    out = client.post("/api/sweeps", json=body).json()
    assert out["planned"] == 4 and out["ids"] == []
    # Two of its four runs are of the finished runs' length (1,200 s); two are one update longer.
    assert out["estimate"] == {
        "timed": 2, "shortest_seconds": 1200.0, "longest_seconds": 1200.0, "timed_from": 3,
        "projected": False,
        "work_seconds": None, "ahead": 1, "slots": 1, "done_in_seconds": None,
    }  # fmt: skip
    same = {**body, "grid": {}, "seeds": 3}
    est = client.post("/api/sweeps", json=same).json()["estimate"]
    # After the run ahead (1,200 s), three more on one slot.
    assert est["work_seconds"] == pytest.approx(3600.0)
    assert est["done_in_seconds"] == pytest.approx(4800.0)
    assert store.get_run(ahead).status == "queued" and len(store.list_runs()) == 4  # nothing queued
    submitted = client.post("/api/sweeps", json={**same, "dry_run": False}).json()
    assert len(submitted["ids"]) == 3 and submitted["estimate"] is None


def test_avnav_submit_dry_run_lists_the_runs_and_their_forecast(client, store: Store, capsys):
    """`avnav submit --dry-run`: the runs a sweep would queue, what tells them apart and the
    forecast the API's dry run gives (same numbers), with nothing queued."""
    from backend.cli import main

    finished_like(store, [1000.0, 1200.0, 1400.0])
    store.create_runs([preset_config("smoke", seed=9)])
    store.worker_alive("w1", max_parallel=1)
    before = len(store.list_runs())
    argv = ["submit", "--preset", "smoke", "--seeds", "3", "--sweep", "lr=0.001", "--dry-run"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "would queue 3 runs (--dry-run: nothing queued)"
    assert lines[1].split() == ["fusion", "dataset", "sounds", "seed", "updates", "lr"]
    assert [line.split()[4] for line in lines[2:5]] == ["0", "1", "2"]  # the seeds
    assert all(line.endswith("lr=0.001") for line in lines[2:5])
    assert lines[5].startswith("each ~20m 0s (the median of 3+ finished runs of its work)")
    assert "; 1h 0m of training in all; all done in ~1h 20m (about " in lines[5], lines[5]
    assert lines[5].endswith(") after 1 run ahead on 1 worker slot")
    assert len(store.list_runs()) == before  # nothing queued
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    body = {"preset": "smoke", "config": {"lr": 0.001}, "seeds": 3, "dry_run": True}
    assert out["estimate"] == client.post("/api/sweeps", json=body).json()["estimate"]
    assert [c["seed"] for c in out["configs"]] == [0, 1, 2] and out["planned"] == 3
    assert (out["ids"], out["count"], out["dry_run"]) == ([], 0, True)  # SweepOut's shape
    # Work no run here has done: said so, and where to size it from.
    assert main(["submit", "--preset", "smoke", "--set", "num_updates=7", "--dry-run"]) == 0
    assert "time: unknown (no finished or running run here" in capsys.readouterr().out


def test_the_cli_names_the_clock_time_as_the_dashboard_does(monkeypatch):
    import datetime as dt

    from backend import cli

    fixed = dt.datetime(2026, 12, 24, 4, 0).astimezone()

    class Clock(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return fixed

    monkeypatch.setattr(dt, "datetime", Clock)
    assert cli._clock(0) == "about 04:00 today"
    assert cli._clock(21 * 3600) == "about 01:00 tomorrow"
    assert cli._clock(3 * 86400) == "about Sun 04:00"
    assert cli._clock(30 * 86400 + 600) == "about 2027-01-23 04:10"
