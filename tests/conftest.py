"""Shared test setup: a fresh simulator cache per test session (nothing read from ~/.cache).

Set AVNAV_TEST_CACHE to a folder to reuse one between runs while developing.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(__file__))  # tests/pg.py

import pytest


@pytest.fixture(scope="session", autouse=True)
def avnav_cache(tmp_path_factory):
    path = os.environ.get("AVNAV_TEST_CACHE") or str(tmp_path_factory.mktemp("avnav-cache"))
    os.environ["AVNAV_CACHE"] = path
    return path


@pytest.fixture(scope="session")
def postgres_server():
    from pg import PostgresServer

    server = PostgresServer()
    server.start()
    yield server
    server.stop()


_databases = iter(range(1, 10_000))


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request, tmp_path):
    """A fresh, empty database of each kind (the store tests run against both)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'experiments.db'}"
    server = request.getfixturevalue("postgres_server")
    return server.create_database(f"test_{next(_databases)}")


# ---- the API on a file SQLite database (test_api.py, test_results.py) -----------------------


@pytest.fixture
def settings(tmp_path, monkeypatch):
    from backend.settings import load_settings

    monkeypatch.setenv("AVNAV_DATABASE_URL", f"sqlite:///{tmp_path / 'experiments.db'}")
    monkeypatch.setenv("AVNAV_RUNS", str(tmp_path / "runs"))
    monkeypatch.delenv("AVNAV_TOKEN", raising=False)
    monkeypatch.setenv("AVNAV_VIEWER_PORT", "off")
    monkeypatch.setenv("AVNAV_ALLOWED_HOSTS", "testserver")  # TestClient's Host header
    return load_settings()


@pytest.fixture
def client(settings):
    from fastapi.testclient import TestClient

    from backend.api.app import create_app

    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def store(client):
    return client.app.state.store


def make_record(**fields):
    """An EpisodeRecord of a made-up 2-step val episode; ``fields`` replace any of its values."""
    from trainer.tracking import EpisodeRecord

    spl = fields.get("spl", 0.5)
    values = {
        "episode_id": "0", "scene_id": "tiny-004", "split": "val", "sounds": "heard",
        "sound": "telephone", "success": float(spl > 0), "spl": spl, "sna": spl / 2,
        "softspl": spl, "num_steps": 12, "num_action": 10, "geodesic_distance": 2.5,
        "distance_to_goal": 0.0, "trajectory": [[0.25, 0.25, 0], [0.75, 0.25, 0]],
        "shortest_path": [[0.25, 0.25], [0.75, 0.25]], "collisions": 0,
    }  # fmt: skip
    return EpisodeRecord(**{**values, **fields})


def episode_row(episode_id: str, spl: float, checkpoint: int = 2, **kw) -> dict:
    """A stored episode (the record and the keys of its row), logged at its checkpoint."""
    logged = {"kind": "eval", "update": checkpoint, "env_steps": 16 * checkpoint}
    for key in list(logged):
        logged[key] = kw.pop(key, logged[key])
    record = make_record(episode_id=episode_id, spl=spl, checkpoint_update=checkpoint, **kw)
    return {**record.to_dict(), **logged}


def finished_runs(store) -> list[int]:
    """Two CRFN and two concat smoke seeds, finished, with curves, a checkpoint row, a val record
    and test records (3 draws of 4 episodes, an audio probe): what a result bundle carries."""
    from trainer.presets import preset_config

    configs = [preset_config("smoke", fusion=f, seed=s) for f in ("crfn", "concat") for s in (0, 1)]
    ids = store.create_runs(configs, tags=["study"])
    for i, run in enumerate(ids):
        store.add_points(
            run,
            [(u, 16 * u, k, 0.1 * i + u / 7) for u in range(1, 9) for k in ("val/spl", "loss")],
        )
        rows = []
        for draw in range(3):
            for k in range(4):
                spl = round((i + 1) * (k + 1) / 17 + draw / 100, 6)
                rows.append(episode_row(str(k), spl, split="test", draw=draw))
        rows.append(episode_row("0", 0.0, split="test", blank="audio", blank_mode="shuffle"))
        rows.append(episode_row("0", 0.5, split="val"))
        store.add_episodes(run, rows)
        store.add_checkpoint(run, 2, 32, "/nowhere/ckpt_2.pt", {"val/spl": 0.1 * i, "val/sr": 0.5})
        store.finish(run, "finished")
    return ids


def finished_like(store, seconds: list[float], **fields) -> list[int]:
    """Smoke runs (seeds 0, 1, ...; ``fields`` of the preset replaced) that finished in one
    attempt, trained here (a run folder), having trained ``seconds`` each (from their start
    to their end): what times a queue."""
    from datetime import timedelta

    from sqlalchemy import update

    from backend.models import Run
    from backend.store import utcnow
    from trainer.presets import preset_config

    ids = store.create_runs([preset_config("smoke", seed=i, **fields) for i in range(len(seconds))])
    end = utcnow()
    with store.write() as s:
        for run, took in zip(ids, seconds, strict=True):
            s.execute(
                update(Run)
                .where(Run.id == run)
                .values(status="finished", attempts=1, run_dir=f"/runs/run-{run}", progress=1.0,
                        started_at=end - timedelta(seconds=took), finished_at=end,
                        trained_seconds=took)
            )  # fmt: skip
    return ids


def training_processes(run_id: int, database_url: str) -> list[int]:
    """The ``backend.child`` processes training run ``run_id`` of the database at
    ``database_url`` only: a test that kills one must not hit a real worker's run that happens
    to have the same id on this machine (one did: it killed a study run of another database)."""
    from pathlib import Path

    found = []
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            environ = (proc / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"backend.child" in argv and argv[-2:] == [str(run_id).encode(), b""]:
            if f"AVNAV_DATABASE_URL={database_url}".encode() in environ:
                found.append(int(proc.name))
    return found
