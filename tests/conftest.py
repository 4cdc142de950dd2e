"""Shared test setup: a fresh simulator cache per test session (nothing read from ~/.cache).

Set AVNAV_TEST_CACHE to a folder to reuse one between runs while developing.
"""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def avnav_cache(tmp_path_factory):
    path = os.environ.get("AVNAV_TEST_CACHE") or str(tmp_path_factory.mktemp("avnav-cache"))
    os.environ["AVNAV_CACHE"] = path
    return path
