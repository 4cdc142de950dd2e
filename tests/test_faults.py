"""Checkpoints that are damaged and the faults around a run: a full disk under its folder or
under the database, its folder removed while it trains. Each says what it is, in one line."""

import os
import re
import shutil
import sqlite3
from pathlib import Path

import pytest
import torch
from sqlalchemy import event

import backend.child as child
from backend.executors import Ended
from backend.settings import load_settings
from backend.store import Store
from backend.worker import Worker
from trainer.checkpoint import checkpoint_path, load_checkpoint, save_checkpoint
from trainer.cli import main as trainer_cli
from trainer.presets import preset_config
from trainer.tracking import WALL_CLOCK, JsonlSink, read_jsonl
from trainer.train import repair_best, train

CONFIG = {"num_updates": 6, "checkpoint_interval": 2}


def no_space(path: Path) -> str:
    """The message of a full disk under ``path``, with any count of free bytes."""
    return rf"no space left on device: {re.escape(str(path))} \([\d,]+ bytes free\)"


def damage(path: Path) -> None:
    """4 KB of random bytes in the middle of a file, as a failing disk or a torn copy leaves."""
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4096] = os.urandom(4096)
    path.write_bytes(bytes(data))


def updates(folder: Path) -> dict[int, dict]:
    """The training lines of a run folder's metrics.jsonl by update, without the wall-clock
    keys (the only ones a resumed run does not reproduce); every update at most once."""
    lines = [line for line in read_jsonl(folder / "metrics.jsonl") if "loss/value" in line]
    by_update = {line["update"]: line for line in lines}
    assert len(by_update) == len(lines), [line["update"] for line in lines]
    return {
        u: {k: v for k, v in line.items() if not k.startswith(WALL_CLOCK)}
        for u, line in by_update.items()
    }


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A smoke run of 6 updates stopped after update 5: checkpoints 4 and 5 on disk."""
    out = tmp_path_factory.mktemp("stopped")
    done = {"update": 0}
    result = train(
        preset_config("smoke", **CONFIG),
        out,
        JsonlSink(out),
        should_stop=lambda: done["update"] >= 5,
        on_update=lambda update, values: done.update(update=update),
    )
    assert result.status == "stopped" and result.update == 5
    assert sorted(p.name for p in (out / "checkpoints").glob("ckpt_*.pt")) == [
        "ckpt_000004.pt",
        "ckpt_000005.pt",
    ]
    return out


@pytest.fixture
def run_copy(stopped_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(stopped_run, out)
    return out


@pytest.fixture
def db_env(tmp_path, monkeypatch):
    """What a worker gives its training process, for backend.child.main run in this process."""
    monkeypatch.setenv("AVNAV_DATABASE_URL", f"sqlite:///{tmp_path / 'experiments.db'}")
    monkeypatch.setenv("AVNAV_RUNS", str(tmp_path / "runs"))
    monkeypatch.setenv("AVNAV_HEARTBEAT_INTERVAL", "1")
    monkeypatch.setenv("AVNAV_WORKER_ID", "w-test")
    return load_settings()


def claimed_run(settings, config, folder: Path | None = None) -> tuple[Store, int, Path]:
    """A run claimed as a worker claims it before starting its process, in ``folder``."""
    store = Store(settings.database_url)
    (run_id,) = store.create_runs([config])
    assert store.claim("w-test").id == run_id
    folder = folder or settings.runs_dir / f"run-{run_id}"
    folder.mkdir(parents=True, exist_ok=True)
    store.set_paths(run_id, str(folder), str(folder / "recording.rrd"))
    return store, run_id, folder


# ---- damaged checkpoints ---------------------------------------------------------------------


def test_a_checkpoint_is_refused_when_damaged_or_not_finite_and_named(tmp_path):
    path = tmp_path / "checkpoints" / "ckpt_000001.pt"
    path.parent.mkdir()
    weights = {"w": torch.arange(100_000, dtype=torch.float32)}
    save_checkpoint(path, config={}, model=weights, update=1)
    assert torch.equal(load_checkpoint(path)["model"]["w"], weights["w"])
    damage(path)
    with pytest.raises(ValueError, match=rf"checkpoint {re.escape(str(path))} is damaged"):
        load_checkpoint(path)
    # Finite weights are checked too: a run that diverged saves a checksum of its NaNs.
    weights["w"][7] = float("nan")
    save_checkpoint(path, config={}, model=weights, update=1)
    with pytest.raises(ValueError, match=rf"checkpoint {re.escape(str(path))} holds non-finite"):
        load_checkpoint(path)


def test_a_checkpoint_without_a_checksum_loads_if_its_weights_are_finite(tmp_path):
    """Checkpoints written before checksums (torch.save alone) still load, and are refused
    when they hold NaN or infinite weights."""
    path = tmp_path / "old.pt"
    weights = {"w": torch.ones(10)}
    torch.save({"format": 1, "config": {}, "model": weights, "update": 3}, path)
    assert load_checkpoint(path)["update"] == 3
    weights["w"][0] = float("inf")
    torch.save({"format": 1, "config": {}, "model": weights, "update": 3}, path)
    with pytest.raises(ValueError, match="holds non-finite"):
        load_checkpoint(path)


def test_resume_skips_a_damaged_checkpoint_and_goes_on_exactly_from_the_newest_good_one(
    run_copy, capsys
):
    before = updates(run_copy)
    assert sorted(before) == [1, 2, 3, 4, 5]
    damaged = checkpoint_path(run_copy, 5)
    damage(damaged)
    result = train(preset_config("smoke", **CONFIG), run_copy, JsonlSink(run_copy), resume=True)
    assert result.status == "finished" and result.update == 6
    err = capsys.readouterr().err
    assert f"checkpoint {damaged} is damaged" in err and "skipped" in err
    after = updates(run_copy)
    assert sorted(after) == [1, 2, 3, 4, 5, 6]  # update 5 redone once, nothing lost
    assert after[5] == before[5]  # ... and redone exactly as the first time


def test_avnav_train_resume_with_no_good_checkpoint_names_each_and_trains_nothing(run_copy, capsys):
    config = preset_config("smoke", **CONFIG).model_dump_json()
    (run_copy / "config.json").write_text(config)
    for update in (4, 5):
        damage(checkpoint_path(run_copy, update))
    before = (run_copy / "metrics.jsonl").read_text()
    assert trainer_cli(["train", "--resume", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for update in (4, 5):
        assert f"checkpoint {checkpoint_path(run_copy, update)} is damaged" in err
    assert "none of the checkpoints" in err.strip().splitlines()[-1]
    assert (run_copy / "metrics.jsonl").read_text() == before


def test_a_worker_s_run_resumes_from_the_newest_recorded_checkpoint_that_loads(
    run_copy, db_env, capsys
):
    store, run_id, folder = claimed_run(db_env, preset_config("smoke", **CONFIG), run_copy)
    for update in (4, 5):
        store.add_checkpoint(run_id, update, 16 * update, str(checkpoint_path(folder, update)), {})
    damage(checkpoint_path(folder, 5))
    assert child.resume_point(store, run_id, folder) == checkpoint_path(folder, 4)
    assert f"checkpoint {checkpoint_path(folder, 5)} is damaged" in capsys.readouterr().err
    # None left: it starts over, as a run that never checkpointed does (and says so).
    damage(checkpoint_path(folder, 4))
    assert child.resume_point(store, run_id, folder) is None
    assert "starting over" in capsys.readouterr().err


def test_eval_of_a_damaged_checkpoint_says_so_in_one_line(run_copy, capsys):
    path = checkpoint_path(run_copy, 4)
    damage(path)
    assert trainer_cli(["eval", "--checkpoint", str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"checkpoint {path} is damaged" in err


def test_a_run_whose_newest_checkpoint_was_deleted_resumes_from_an_older_one(
    run_copy, db_env, capfd
):
    """The database records checkpoint 5, its file is gone: the run goes on from 4 (it used to
    start again from update 1)."""
    store, run_id, folder = claimed_run(db_env, preset_config("smoke", **CONFIG), run_copy)
    for update in (4, 5):
        store.add_checkpoint(run_id, update, 16 * update, str(checkpoint_path(folder, update)), {})
    fps = [line["perf/fps"] for line in read_jsonl(folder / "metrics.jsonl") if "perf/fps" in line]
    checkpoint_path(folder, 5).unlink()
    assert child.main(run_id) == 0
    assert store.get_run(run_id).status == "finished"
    assert "resuming from the checkpoint at update 4" in capfd.readouterr().out
    lines = [line for line in read_jsonl(folder / "metrics.jsonl") if "perf/fps" in line]
    assert [line["update"] for line in lines] == [1, 2, 3, 4, 5, 6]
    # Updates 1-4 were not trained again: their lines are the first attempt's.
    assert [line["perf/fps"] for line in lines[:4]] == fps[:4]


# ---- a full disk, a removed folder ---------------------------------------------------------


def plant_full_disk(path: Path) -> None:
    """Make the next write to ``path``'s temporary file hit a full disk (/dev/full answers
    every write with ENOSPC), without filling one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".tmp").symlink_to("/dev/full")


def test_a_full_disk_under_the_run_folder_fails_the_run_saying_so(db_env, capfd):
    store, run_id, folder = claimed_run(db_env, preset_config("smoke"))
    plant_full_disk(checkpoint_path(folder, 2))
    assert child.main(run_id) == 1
    run = store.get_run(run_id)
    assert run.status == "failed"
    assert re.fullmatch(no_space(checkpoint_path(folder, 2)), run.error), run.error
    assert not list(folder.rglob("*.tmp"))  # the half-written file is gone
    assert "Traceback" not in capfd.readouterr().err


def test_a_full_disk_under_avnav_train_s_folder_is_one_line_and_its_status(tmp_path, capsys):
    out = tmp_path / "run"
    plant_full_disk(checkpoint_path(out, 2))
    assert trainer_cli(["train", "--preset", "smoke", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert re.search(no_space(checkpoint_path(out, 2)), err[-1]), err
    status = (out / "status.json").read_text()
    assert '"status": "failed"' in status and "no space left on device" in status
    assert not list(out.rglob("*.tmp"))


def test_a_run_folder_removed_while_training_fails_saying_so(tmp_path):
    out = tmp_path / "run"

    def remove_the_folder(update, values):
        shutil.rmtree(out)

    with pytest.raises(Exception) as raised:
        train(preset_config("smoke"), out, JsonlSink(out), on_update=remove_the_folder)
    assert str(raised.value) == f"the run folder {out} was removed while training"
    assert not out.exists()  # not made again by a checkpoint


# ---- a database that cannot be written -------------------------------------------------------


class Unwritable:
    """A store's database refusing every write while ``on``, with SQLite's own error for a
    full disk (reads go on)."""

    def __init__(self, store: Store):
        self.on = False
        event.listen(store.engine, "before_cursor_execute", self._refuse)

    def _refuse(self, conn, cursor, statement, parameters, context, executemany):
        if self.on and statement.split(None, 1)[0].upper() in ("INSERT", "UPDATE", "DELETE"):
            raise sqlite3.OperationalError("database or disk is full")


def test_a_full_disk_under_the_database_fails_the_run_saying_so(db_env, monkeypatch):
    """The database cannot grow (a full disk; here SQLite's max_page_count): the run fails
    with that reason instead of being left "running"."""
    store, run_id, _ = claimed_run(db_env, preset_config("smoke"))
    database = Path(db_env.database_url.removeprefix("sqlite:///"))

    def full_store(url):
        capped = Store(url)

        @event.listens_for(capped.engine, "connect")
        def cap(dbapi_connection, _record):
            pages = dbapi_connection.execute("PRAGMA page_count").fetchone()[0]
            dbapi_connection.execute(f"PRAGMA max_page_count = {pages}")

        capped.engine.dispose()  # the connections opened before the cap
        return capped

    monkeypatch.setattr(child, "Store", full_store)
    assert child.main(run_id) == 1
    run = store.get_run(run_id)
    assert run.status == "failed" and re.fullmatch(no_space(database), run.error), run.error


class _EndedJob:
    """A job whose process has ended, failing, as a child that could not record why does."""

    def __init__(self, run_id: int, log_tail: str):
        self.run_id, self.log_tail = run_id, log_tail

    def poll(self):
        return Ended(1, self.log_tail)

    def stop(self):
        pass

    def kill(self):
        pass


class _Executor:
    name = "local"

    def __init__(self, log_tail: str):
        self.log_tail = log_tail

    def capacity(self):
        return 1

    def start(self, run_id, config, env, log):
        return _EndedJob(run_id, self.log_tail)

    def close(self):
        pass


def test_a_worker_records_its_run_s_failure_once_the_database_takes_writes_again(db_env):
    store = Store(db_env.database_url)
    (run_id,) = store.create_runs([preset_config("smoke")])
    reason = "no space left on device: /data/experiments.db (0 bytes free)"
    worker = Worker(store, db_env, executor=_Executor(f"training...\n{reason}\n"))
    full = Unwritable(store)
    worker.step()  # claims the run; its process ends at once, failing
    full.on = True
    worker.step()  # nothing can be written: the worker goes on, holding the outcome
    assert store.get_run(run_id).status == "running"
    full.on = False
    worker.step()
    run = store.get_run(run_id)
    assert run.status == "failed" and reason in run.error


def test_health_is_degraded_while_the_database_cannot_be_written(client, monkeypatch):
    import backend.store

    store = client.app.state.store
    database = store.engine.url.database
    monkeypatch.setattr(backend.store, "WRITE_PROBE_SECONDS", 0.0, raising=False)  # every call
    full = Unwritable(store)
    assert client.get("/api/health").json()["status"] == "ok"
    full.on = True
    health = client.get("/api/health").json()
    assert health["status"] == "degraded"
    assert re.fullmatch(no_space(Path(database)), health["reason"]), health
    full.on = False
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["reason"] is None
    # A disk with (next to) nothing free fails the next writes: said before they fail.
    usage = shutil.disk_usage(Path(database).parent)
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage._replace(free=4096))
    health = client.get("/api/health").json()
    assert health["status"] == "degraded"
    assert health["reason"] == f"no space left on device: {database} (4,096 bytes free)"


def test_a_damaged_best_checkpoint_is_rebuilt_from_the_checkpoint_of_its_update(tmp_path, capsys):
    """best.pt (the best val check's weights, which the final test plays) is damaged while the
    run is stopped: the resume says so and writes it again from the numbered checkpoint of
    that update, and the run finishes."""
    config = preset_config("smoke", num_updates=6, checkpoint_interval=2, eval_interval=4)
    done = {"update": 0}
    stopped = train(config, tmp_path, JsonlSink(tmp_path), should_stop=lambda: done["update"] >= 5,
                    on_update=lambda update, values: done.update(update=update))  # fmt: skip
    assert stopped.status == "stopped"
    best = tmp_path / "checkpoints" / "best.pt"
    assert load_checkpoint(best)["update"] == 4  # the val check of update 4
    damage(best)
    resumed = load_checkpoint(checkpoint_path(tmp_path, 5))
    assert resumed["best_update"] == 4
    repair_best(tmp_path, resumed, config)  # what a resume does first
    assert f"checkpoint {best} is damaged" in capsys.readouterr().err
    rebuilt, source = load_checkpoint(best), load_checkpoint(checkpoint_path(tmp_path, 4))
    assert rebuilt["update"] == 4
    assert all(torch.equal(rebuilt["model"][k], v) for k, v in source["model"].items())
    damage(best)
    result = train(config, tmp_path, JsonlSink(tmp_path), resume=True)
    assert result.status == "finished", result


def test_health_answers_at_once_behind_a_long_write(client, monkeypatch):
    """A transaction holding SQLite's write lock (a study's import holds it for seconds): the
    health's write probe waits behind it, health does not, and a busy database is no fault."""
    import threading
    import time

    import backend.store

    monkeypatch.setattr(backend.store, "WRITE_PROBE_SECONDS", 0.0)
    store = client.app.state.store
    holding, release = threading.Event(), threading.Event()

    def long_write():
        with store.write():
            holding.set()
            release.wait(20)

    writer = threading.Thread(target=long_write)
    writer.start()
    try:
        assert holding.wait(10)
        began = time.monotonic()
        health = client.get("/api/health").json()
        waited = time.monotonic() - began
        assert health["status"] == "ok", health
        assert waited < backend.store.PROBE_WAIT_SECONDS + 5, waited  # not the write's 20 s
    finally:
        release.set()
        writer.join()
