"""The queue's forecast: queued runs timed by the finished runs that did the same work, laid
onto the live workers' slots (backend/forecast.py), served by GET /api/queue and printed by
`avnav runs`."""

import pytest
from conftest import finished_like
from sqlalchemy import update

from backend.cli import main
from backend.forecast import RECENT, Expected, expected_duration, plan
from backend.models import Run
from backend.store import Store
from trainer.presets import preset_config

BASE = preset_config("smoke").model_dump()


def config(**fields) -> dict:
    return {**BASE, **fields}


def test_a_queued_run_is_timed_by_the_finished_runs_that_did_the_same_work():
    finished = [
        (config(seed=0), 100.0),
        (config(seed=1, fusion="concat", sounds="unheard", lr=0.1), 300.0),  # the same work
        (config(seed=0, num_updates=BASE["num_updates"] * 2), 5000.0),  # twice the updates
        (config(seed=0, test_draws=BASE["test_draws"] + 2), 7000.0),  # more evaluation
        (config(seed=0, precision="bf16"), 60.0),  # another precision
    ]
    assert expected_duration(config(seed=7, fusion="concat-ln"), finished) == Expected(200.0, 2)
    assert expected_duration(config(num_updates=BASE["num_updates"] * 2), finished) == Expected(
        5000.0, 1
    )
    assert expected_duration(config(num_envs=BASE["num_envs"] + 1), finished) == Expected()
    assert expected_duration(config(), []) == Expected()


def test_auto_fields_match_what_workers_resolved_them_to_and_the_latest_runs_count():
    # Finished runs hold their resolved precision; a queued "auto" matches any of them.
    finished = [(config(precision="fp32", seed=s), 10.0 * (s + 1)) for s in range(RECENT + 3)]
    got = expected_duration(config(precision="auto"), finished)
    # The median of the latest RECENT (the machine changes from day to day): 40..80 -> 60.
    assert got == Expected(60.0, RECENT)
    assert expected_duration(config(precision="bf16"), finished) == Expected()


def test_queued_runs_take_the_slot_that_frees_first():
    hour = Expected(3600.0, 3)
    running = [(1, 600.0, hour, 0.8), (2, None, hour, 0.25)]  # run 2: no ETA yet
    queued = [(3, hour), (4, Expected(60.0, 1)), (5, hour)]
    got = plan(running, queued, slots=2)
    ends = {r.id: (r.starts_in, r.done_in) for r in got.runs}
    # Run 2 has 3/4 of its hour left; run 3 takes run 1's slot at 600 s.
    assert ends[1] == (0.0, 600.0) and ends[2] == (0.0, 2700.0)
    assert ends[3] == (600.0, 4200.0)
    assert ends[4] == (2700.0, 2760.0)  # run 2's slot freed first
    assert ends[5] == (2760.0, 6360.0)
    assert got.done_in == 6360.0
    assert got.work_seconds == pytest.approx(600 + 2700 + 3600 + 60 + 3600)


def test_one_slot_runs_them_in_turn_and_a_run_of_unknown_length_holds_its_slot():
    hour = Expected(3600.0, 2)
    got = plan([], [(1, hour), (2, Expected()), (3, hour)], slots=1)
    assert [(r.starts_in, r.done_in) for r in got.runs] == [
        (0.0, 3600.0),
        (3600.0, None),
        (None, None),
    ]
    assert got.done_in is None and got.work_seconds is None
    two = plan([], [(1, hour), (2, Expected()), (3, hour)], slots=2)
    assert [(r.starts_in, r.done_in) for r in two.runs] == [
        (0.0, 3600.0),
        (0.0, None),
        (3600.0, 7200.0),
    ]


def test_with_no_worker_alive_nothing_starts_but_the_work_is_still_counted():
    hour = Expected(3600.0, 2)
    got = plan([], [(1, hour), (2, hour)], slots=0)
    assert [(r.starts_in, r.done_in) for r in got.runs] == [(None, None), (None, None)]
    assert got.done_in is None and got.work_seconds == 7200.0
    assert plan([], [], slots=1).done_in == 0.0  # nothing queued: done now


def test_the_api_and_the_cli_say_when_the_queue_is_done(client, store: Store, capsys):
    finished_like(store, [1000.0, 1200.0, 1400.0])
    # A resumed run's wall-clock counts its wait between attempts; an imported one trained
    # elsewhere: neither times the queue.
    finished_like(store, [99_000.0])
    with store.write() as s:
        s.execute(update(Run).where(Run.id == 4).values(attempts=3))
    finished_like(store, [50.0])
    with store.write() as s:
        s.execute(update(Run).where(Run.id == 5).values(run_dir=None))

    running, a, b = store.create_runs([preset_config("smoke", seed=s) for s in (7, 8, 9)])
    assert store.claim("w1").id == running
    store.heartbeat(running, "w1", progress=0.5, eta_seconds=300.0)
    body = client.get("/api/queue").json()
    # No worker alive: the queue waits, but each run's duration is known.
    assert body["slots"] == 0 and body["done_in_seconds"] is None
    assert body["work_seconds"] == pytest.approx(300 + 2 * 1200)
    by_id = {r["id"]: r for r in body["runs"]}
    assert list(by_id) == [running, a, b]
    assert by_id[a] == {
        "id": a, "status": "queued", "expected_seconds": pytest.approx(1200.0),
        "expected_from": 3,
        "starts_in_seconds": None, "done_in_seconds": None,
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
    assert lines[-1] == "2 runs queued: all done in ~45m 0s on 1 worker slot"
    assert main(["runs", "--status", "finished"]) == 0
    assert "queued" not in capsys.readouterr().out  # no forecast under a list of finished runs

    store.worker_gone("w1")
    assert main(["runs"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "2 runs queued (~45m 0s of running); no worker is alive to take them"
        " (start one: avnav worker)"
    )
