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
