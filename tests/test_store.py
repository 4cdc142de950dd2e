"""The experiment store on SQLite and on a real PostgreSQL server."""

import os
import sqlite3
import stat
import threading

import pytest
from conftest import episode_row, make_record
from sqlalchemy import select, text

from backend.db import StoreError, current_revision, head_revision, make_engine, migrate
from backend.db_sink import DBSink
from backend.models import MetricPoint
from backend.store import Store
from trainer.presets import preset_config


def smoke(n=1, **kw):
    return [preset_config("smoke", seed=i, **kw) for i in range(n)]


def test_schema_is_created_and_migrated_once(db_url):
    store = Store(db_url)
    assert current_revision(store.engine) == head_revision() == "0014"
    Store(db_url)  # a second opener finds the schema at head and changes nothing
    assert store.create_runs(smoke(2)) == [1, 2]


def test_the_migrations_build_the_schema_the_models_declare(db_url):
    """A field added to a record (trainer.tracking.EpisodeRecord) or a model without its
    migration shows here, not as a missing column in someone's database."""
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from backend.models import Base

    store = Store(db_url)
    with store.engine.connect() as conn:
        opts = {"compare_type": True, "compare_server_default": True}
        assert compare_metadata(MigrationContext.configure(conn, opts=opts), Base.metadata) == []
    with store.engine.begin() as conn:  # ... and the check sees a missing column
        conn.execute(text("ALTER TABLE episodes DROP COLUMN collisions"))
    with store.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert [d[0] for d in diff] == ["add_column"] and diff[0][3].name == "collisions"


def test_claims_are_atomic_across_threads(db_url):
    store = Store(db_url)
    store.create_runs(smoke(20))
    got: list[int] = []
    lock = threading.Lock()

    def claimer(name):
        s = Store(db_url, engine=make_engine(db_url))
        while (run := s.claim(name)) is not None:
            with lock:
                got.append(run.id)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == list(range(1, 21))  # every run once, none twice
    assert store.claim("late") is None
    assert {r.status for r in store.list_runs()} == {"running"}


def test_heartbeat_stale_requeue_and_cancel(db_url):
    store = Store(db_url)
    a, b, c = store.create_runs(smoke(3))
    run = store.claim("w1")
    assert run.id == a and run.attempts == 1 and run.worker_id == "w1"
    assert store.heartbeat(a, "w1", progress=0.5, update=3, phase="training", eta_seconds=60.0)
    assert not store.heartbeat(a, "someone-else")
    assert store.get_run(a).progress == 0.5 and store.get_run(a).eta_seconds == 60.0
    assert store.requeue_stale(3600) == []
    assert store.requeue_stale(0) == [a]
    requeued = store.get_run(a)
    assert requeued.status == "queued" and requeued.worker_id is None
    assert requeued.phase is None and requeued.eta_seconds is None  # what only a running run has
    assert store.claim("w2").attempts == 2
    assert store.request_cancel(b) == "cancelled"  # queued: cancelled at once
    assert store.request_cancel(a) == "running" and store.cancel_requested(a)
    with pytest.raises(KeyError):
        store.request_cancel(999)
    store.finish(a, "cancelled")
    assert store.get_run(a).finished_at is not None
    assert [r.id for r in store.list_runs("queued")] == [c]
    # A run asked to stop whose worker then died is cancelled, not trained again.
    assert store.claim("w3").id == c and store.request_cancel(c) == "running"
    assert store.heartbeat(c, "w3", eta_seconds=30.0)
    assert store.requeue_stale(0) == []
    run = store.get_run(c)
    assert run.status == "cancelled" and run.worker_id is None and run.finished_at is not None
    assert run.eta_seconds is None


def record(i, update):
    return make_record(episode_id=str(i), spl=0.5, sna=0.4, softspl=0.6, checkpoint_update=update)


def test_db_sink_buffers_checkpoints_and_resumes(db_url):
    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    sink = DBSink(store, run, flush_seconds=3600)
    for u in range(1, 7):
        sink.log_scalars(u, 16 * u, {"train/return": float(u), "fusion/beta_v": 0.2})
    assert store.series(run, "train/return") == []  # still buffered
    sink.log_episodes(4, 64, "eval", [record(0, 4), record(1, 4)])
    sink.log_checkpoint(4, 64, "ckpt_4.pt", {"val/spl": 0.5, "val/sr": 1.0, "val/sna": 0.4})
    # Everything the checkpoint covers was written before it.
    assert [u for u, _, _ in store.series(run, "train/return")] == [1, 2, 3, 4, 5, 6]
    assert store.get_run(run).best_val_spl == 0.5
    sink.log_checkpoint(6, 96, "ckpt_6.pt", {"val/spl": 0.7})
    assert store.get_run(run).best_val_spl == 0.7
    sink.resume_from(4)
    assert [u for u, _, _ in store.series(run, "train/return")] == [1, 2, 3, 4]
    assert store.latest_checkpoint(run).update == 4 and store.get_run(run).best_val_spl == 0.5
    # An undefined value (NaN explained variance) is left out, not a failed write.
    sink.log_scalars(5, 80, {"train/return": 5.5, "ppo/explained_variance": float("nan")})
    sink.close()
    assert store.series(run, "train/return")[-1] == (5, 80, 5.5)
    assert store.series(run, "ppo/explained_variance") == []
    assert [e.episode_id for e in store.episodes(run)] == ["0", "1"]


def test_db_sink_writes_a_phase_and_its_count_as_one_line(db_url):
    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    assert store.claim("w1").id == run
    sink = DBSink(store, run, worker_id="w1")
    sink.set_status(
        "running", phase="val check of update 2", episodes_done=1240, episodes_total=3000
    )
    assert store.get_run(run).phase == "val check of update 2: 1,240 / 3,000 episodes"
    sink.set_status("running", phase="training", progress=0.5)
    assert store.get_run(run).phase == "training" and store.get_run(run).progress == 0.5


def test_points_are_written_in_bulk(db_url):
    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    store.add_points(run, [(u, u * 10, "loss/value", u / 2) for u in range(5000)])
    series = store.series(run, "loss/value")
    assert len(series) == 5000 and series[10] == (10, 100, 5.0)


def test_eval_scores_are_one_split_and_one_probe_of_the_evaluated_episodes(db_url):
    """What a results table reads: the scores of a split's evaluated episodes, the normal
    evaluation or one probe (and one blank mode if asked), never training episodes."""
    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    store.add_episodes(
        run,
        [
            episode_row("0", 0.5, split="test", draw=0),
            episode_row("0", 0.7, split="test", draw=1),
            episode_row("1", 0.1, split="val"),
            episode_row("0", 0.2, split="test", blank="audio", blank_mode="shuffle"),
            episode_row("0", 0.3, split="test", blank="audio", blank_mode="zero"),
            episode_row("0", 0.9, split="test", kind="train"),
        ],
    )
    normal = store.eval_scores(run, "test")
    assert [(e.episode_id, e.draw, e.spl) for e in normal] == [("0", 0, 0.5), ("0", 1, 0.7)]
    assert normal[0].checkpoint_update == 2 and normal[0].blank_mode is None
    assert {e.success for e in normal} <= {0.0, 1.0} and normal[0].sna >= 0
    assert [e.spl for e in store.eval_scores(run, "test", "audio")] == [0.2, 0.3]
    assert [e.spl for e in store.eval_scores(run, "test", "audio", "zero")] == [0.3]
    assert [e.spl for e in store.eval_scores(run, "val")] == [0.1]
    assert store.eval_scores(run, "test", "visual") == []


def test_episodes_written_through_the_driver_read_back_as_the_orm_wrote_them(db_url):
    """add_episodes skips the ORM (driver executemany / COPY): every column, JSON lists,
    nulls and the defaults of fields an old row lacks must come back as an ORM insert's."""
    from sqlalchemy import insert

    from backend.models import Episode

    store = Store(db_url)
    fast, orm = store.create_runs(smoke(2))
    rows = [
        episode_row("0", 0.5, split="test", draw=1, blank="audio", blank_mode="shuffle"),
        episode_row("1", 0.25, split="val", kind="train", collisions=3),
    ]
    old = {k: v for k, v in episode_row("2", 0.0).items() if k not in ("draw", "blank")}
    rows.append(old)
    store.add_episodes(fast, rows)
    with store.write() as s:
        s.execute(insert(Episode), [{"run_id": orm, **r} for r in rows])
    columns = [c.name for c in Episode.__table__.columns if c.name not in ("id", "run_id")]

    def stored(run):
        return [{c: getattr(e, c) for c in columns} for e in store.episodes(run)]

    assert stored(fast) == stored(orm)
    assert stored(fast)[2]["draw"] == 0 and stored(fast)[2]["blank"] is None
    assert stored(fast)[0]["trajectory"] == rows[0]["trajectory"] != []
    with pytest.raises(ValueError, match=r"lacks \['spl'\]"):
        store.add_episodes(fast, [{k: v for k, v in rows[0].items() if k != "spl"}])
    assert len(store.episodes(fast)) == 3  # nothing of the refused write was kept


def test_run_states_read_again_the_stopped_runs_only_when_they_change(db_url):
    """The run list's poll reads only the runs that can change while the stopped runs'
    fingerprint holds, so every write that stops, changes, adds or removes a stopped run must
    change it: a poll that missed one would show a stale list until the server restarts."""
    from backend import queries

    store = Store(db_url)
    a, b, c = store.create_runs(smoke(3))
    fingerprint, states, whole = queries.run_states(store)
    assert whole and set(states) == {a, b, c}

    def poll():
        nonlocal fingerprint
        fingerprint, states, whole = queries.run_states(store, fingerprint)
        return states, whole

    update = queries.STATE_FIELDS.index("update")
    assert poll() == ({r: states[r] for r in (a, b, c)}, False)  # nothing stopped yet
    store.request_cancel(a)  # queued -> cancelled
    states, whole = poll()
    assert whole and states[a][0] == "cancelled"
    assert poll()[1] is False and set(poll()[0]) == {b, c}
    assert store.claim("w").id == b
    store.heartbeat(b, "w", update=5)
    states, whole = poll()
    assert not whole and states[b][update] == 5
    store.finish(b, "finished", update=7)
    states, whole = poll()
    assert whole and states[b][:1] == ("finished",) and states[b][update] == 7
    store.finish(b, "finished", update=9)  # a second finish changes a stopped run
    states, whole = poll()
    assert whole and states[b][update] == 9
    store.delete(a)
    states, whole = poll()
    assert whole and a not in states
    store.request_cancel(c)
    poll()
    store.resume(c)
    states, whole = poll()
    assert whole and states[c][0] == "queued"
    (d,) = store.create_runs(smoke(1))  # a new queued run can change: read every poll
    states, whole = poll()
    assert not whole and set(states) == {c, d}


def test_rollups_written_in_small_batches_equal_a_rebuild_from_the_points(db_url):
    """Incremental rollups (many flushes into one bucket, a batch out of update order, a
    truncation that cuts buckets, writes after it) agree exactly with the points."""
    import random

    from backend.models import MetricRollup
    from backend.rollups import LEVELS

    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    rng = random.Random(0)
    rows = [(u, 16 * u, k, rng.uniform(-5, 5)) for u in range(1, 3001) for k in ("a", "b")]
    for lo in range(0, 2000, 37):  # 37 rows a flush: every bucket gets many partial writes
        batch = rows[lo : lo + 37]
        store.add_points(run, batch[::-1] if lo % 2 else batch)
    store.truncate_after(run, 700)  # cuts a 64- and the first 1,024-update bucket
    store.add_points(run, [r for r in rows if r[0] > 700 and r[0] <= 1500])
    store.add_points(run, rows[3000:])  # updates 1501..3000

    kept = [r for r in rows if r[0] <= 1500] + rows[3000:]
    want = {}
    for u, e, k, v in kept:
        for level in LEVELS:
            want.setdefault((k, level, u // level), []).append((u, e, v))
    with store.read() as s:
        got = {
            (r.key, r.level, r.bucket): r
            for r in s.scalars(select(MetricRollup).where(MetricRollup.run_id == run))
        }
    assert got.keys() == want.keys()
    for bucket, points in want.items():
        r = got[bucket]
        us, es, vs = zip(*points, strict=True)
        assert (r.upd_lo, r.upd_hi, r.env_lo, r.env_hi) == (min(us), max(us), min(es), max(es))
        assert (r.vmin, r.vmax, r.n) == (min(vs), max(vs), len(vs))
        assert r.vsum == pytest.approx(sum(vs), abs=1e-9)


def test_upgrade_from_the_first_migration_keeps_data(db_url):
    engine = make_engine(db_url)
    migrate(engine, db_url, "0001")
    assert current_revision(engine) == "0001"
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO runs (id, name, status, config, seed, fusion, dataset, sounds, tags,"
                ' notes, created_at, cancel_requested, attempts, progress, "update", env_steps)'
                " VALUES (1, 'old', 'finished', '{}', 0, 'crfn', 'tiny', 'heard', '[]', 'kept',"
                " '2026-01-01 00:00:00', false, 1, 1.0, 5, 80)"
            )
        )
        conn.execute(
            text(
                'INSERT INTO episodes (run_id, kind, "update", env_steps, checkpoint_update, split,'
                " sounds, episode_id, scene_id, sound, success, spl, sna, softspl, num_steps,"
                " num_action, geodesic_distance, distance_to_goal, trajectory, shortest_path)"
                " VALUES (1, 'eval', 5, 80, 5, 'val', 'heard', '7', 'tiny-004', 'telephone', 1,"
                " 0.9, 0.8, 0.9, 12, 11, 2.5, 0, '[[0, 0, 0]]', '[[0, 0]]')"
            )
        )
    store = Store(db_url)  # migrates to head
    assert current_revision(store.engine) == "0014"
    assert store.get_run(1).phase is None  # 0008: an old run is doing nothing
    assert store.get_run(1).eta_seconds is None  # 0010: nor has time left
    assert store.get_run(1).trained_seconds == 0.0  # 0011: no start or folder, nothing trained
    assert store.get_run(1).notes == "kept"
    (episode,) = store.episodes(1)
    assert episode.episode_id == "7" and episode.spl == 0.9 and episode.blank is None
    assert episode.draw == 0 and episode.blank_mode is None  # 0005: one draw, no probe


def test_the_trained_seconds_of_finished_runs_are_filled_in_by_0011(db_url):
    """A run of one attempt that finished here trained from its start to its end; a run of
    several, or one imported (no run folder), is left at 0: its waits are not known."""
    engine = make_engine(db_url)
    migrate(engine, db_url, "0010")
    with engine.begin() as conn:
        for run, attempts, folder in (
            (1, 1, "'/runs/run-1'"),
            (2, 2, "'/runs/run-2'"),
            (3, 1, "NULL"),
        ):
            conn.execute(
                text(
                    "INSERT INTO runs (id, name, status, config, seed, fusion, dataset, sounds,"
                    ' tags, notes, created_at, cancel_requested, attempts, progress, "update",'
                    " env_steps, started_at, finished_at, run_dir)"
                    f" VALUES ({run}, 'old', 'finished', '{{}}', 0, 'crfn', 'tiny', 'heard', '[]',"
                    f" '', '2026-01-01 00:00:00', false, {attempts}, 1.0, 5, 80,"
                    f" '2026-01-01 10:00:00', '2026-01-01 11:30:00', {folder})"
                )
            )
    store = Store(db_url)
    trained = [store.get_run(i).trained_seconds for i in (1, 2, 3)]
    assert trained == [pytest.approx(5400.0, abs=1e-3), 0.0, 0.0]


def test_point_ids_are_never_reused_after_a_truncation(db_url):
    """Live streams resume from the last id a client saw: a resumed run's points must be newer."""
    store = Store(db_url)
    (run,) = store.create_runs(smoke())
    store.add_points(run, [(u, u * 10, "train/return", float(u)) for u in range(1, 6)])
    with store.read() as s:
        before = max(s.scalars(select(MetricPoint.id)))
    store.truncate_after(run, 3)
    store.add_points(run, [(4, 40, "train/return", 4.5)])
    with store.read() as s:
        ids = sorted(s.scalars(select(MetricPoint.id)))
    assert len(ids) == 4 and ids[-1] > before


def test_a_corrupt_or_read_only_sqlite_file_gives_a_clear_error(tmp_path):
    corrupt = tmp_path / "corrupt.db"
    corrupt.write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError, match="not a SQLite database or is corrupt"):
        Store(f"sqlite:///{corrupt}")
    assert corrupt.read_bytes().startswith(b"this is not")  # nothing overwritten
    good = tmp_path / "ro" / "experiments.db"
    good.parent.mkdir()
    Store(f"sqlite:///{good}").create_runs(smoke())
    for path in good.parent.iterdir():
        os.chmod(path, stat.S_IRUSR | stat.S_IRGRP)
    os.chmod(good.parent, stat.S_IRUSR | stat.S_IXUSR)
    try:
        if os.geteuid() == 0:  # root ignores permissions: use SQLite's own read-only mode
            url = f"sqlite:///file:{good}?mode=ro&uri=true"
        else:
            url = f"sqlite:///{good}"
        with pytest.raises(StoreError, match="read-only|cannot be opened"):
            Store(url).create_runs(smoke())
    finally:
        os.chmod(good.parent, stat.S_IRWXU)
    assert sqlite3.connect(good).execute("select count(*) from runs").fetchone() == (1,)
    with pytest.raises(StoreError, match="does not exist"):
        Store(f"sqlite:///{tmp_path / 'nowhere' / 'x.db'}")
