"""Every parameter combination of the live streams, against a real server in its own process:
while each stream is open and after it closes, /api/health still answers at once.

A stream that loops without awaiting freezes the server's event loop for every other client
(``episodes=none`` did, forever, also after its client left). The server runs as a separate
``avnav serve`` process so that a frozen one cannot take the test process down with it: it is
killed at the end whatever happened.
"""

import itertools
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from conftest import episode_row
from test_dashboard import free_port, wait_healthy
from test_worker import ROOT

from backend import queries
from backend.models import Run
from backend.store import Store
from trainer.presets import preset_config

# s: an idle server answers in milliseconds, a loaded one (CI, 2 busy cores) in a few; a frozen
# one never does
HEALTH_TIMEOUT = 10.0
OPEN_SECONDS = 0.2  # how long each stream is read before the client leaves
PARALLEL = 4  # streams open at once
ENDS_WITHIN = 10.0  # s: a finished run's stream sends what it has, then ``end``


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """``avnav serve`` on a database with a finished, a running and a queued run (points and
    episodes in the first two): base URL, {what: run id}, the last point and episode ids."""
    tmp = tmp_path_factory.mktemp("streams")
    url = f"sqlite:///{tmp / 'experiments.db'}"
    store = Store(url)
    finished, running, queued = store.create_runs([preset_config("smoke")] * 3)
    for run in (finished, running):
        store.add_points(run, [(u, 16 * u, "fusion/beta_v", 0.2) for u in range(1, 30)])
        store.add_points(run, [(u, 16 * u, "val/spl", 0.5) for u in range(5, 30, 5)])
        store.add_episodes(run, [episode_row(str(i), 0.5, scene_id="tiny-000") for i in range(3)])
    store.add_episodes(running, [{**episode_row("9", 0.1), "kind": "train"}])
    store.finish(finished, "finished")
    with store.write() as s:  # running as a worker would have it, without one
        s.get(Run, running).status = "running"
    port = free_port()
    env = {**os.environ, "AVNAV_DATABASE_URL": url, "AVNAV_RUNS": str(tmp / "runs"),
           "AVNAV_VIEWER_PORT": "off"}  # fmt: skip
    env.pop("AVNAV_TOKEN", None)
    log = tmp / "serve.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "backend", "serve", "--port", str(port)],
        cwd=ROOT, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        wait_healthy(base, log=log)
        heads = (queries.last_point_id(store), queries.last_episode_id(store))
        yield base, {"finished": finished, "running": running, "queued": queued}, heads
    finally:
        proc.kill()
        proc.wait(timeout=10)


def healthy(base: str) -> bool:
    try:
        return httpx.get(f"{base}/api/health", timeout=HEALTH_TIMEOUT).status_code == 200
    except httpx.TimeoutException:
        return False


def read_for(response, seconds: float) -> bytes | None:
    """What a stream sent if it ended within ``seconds``, else None (a live one sends nothing
    for a while: the read times out, which the client's read timeout bounds)."""
    deadline, sent = time.monotonic() + seconds, b""
    try:
        for chunk in response.iter_raw():
            sent += chunk
            if time.monotonic() > deadline:
                return None
    except httpx.ReadTimeout:
        return None
    return sent


def cursors(heads: tuple[int, int]) -> dict[str, str | None]:
    points, episodes = heads
    return {
        "start": None,
        "zero": "0.0.",
        "middle": f"{points // 2}.{episodes // 2}.running",
        "heads": f"{points}.{episodes}.finished",
        "beyond": f"{points + 1000}.{episodes + 1000}.",
    }


def stream_cases(runs: dict, heads) -> list[tuple[str, dict, dict]]:
    """(path, query, headers) for every combination of run, episodes, keys and cursor (as
    ``after``; and as ``Last-Event-ID`` beside an ``after`` it wins over); and the run list's
    stream."""
    cases = []
    points = cursors(heads)
    for (_, run), episodes, keys, (_, cursor) in itertools.product(
        runs.items(),
        ("all", "eval", "train", "none"),
        (None, "fusion/beta_v", "val/spl,no/such-key"),
        points.items(),
    ):
        query = {"episodes": episodes} | ({"keys": keys} if keys else {})
        path = f"/api/runs/{run}/events"
        cases.append((path, query | ({"after": cursor} if cursor else {}), {}))
        if keys is None and cursor == points["middle"]:
            cases.append((path, query | {"after": "0.0."}, {"Last-Event-ID": cursor}))
    cases.append(("/api/events", {}, {}))
    return cases


def test_no_stream_freezes_the_server(server):
    base, runs, heads = server
    cases = stream_cases(runs, heads)
    assert len(cases) == 3 * 4 * 3 * 5 + 3 * 4 + 1
    finished = f"/api/runs/{runs['finished']}/events"
    frozen = threading.Event()  # a frozen server stays frozen: the cases after it say nothing

    def run(case) -> list[tuple]:
        if frozen.is_set():
            return []
        path, query, headers = case
        found = probe(client, base, path, query, headers, ends=path == finished)
        if any(p != "did not end" for p in found):
            frozen.set()
        return [(p, path, query, headers) for p in found]

    # A few streams open at once (each still probed while it is open): the cases take a
    # quarter of the time they take one after the other.
    limits = httpx.Limits(max_connections=4 * PARALLEL)
    with httpx.Client(base_url=base, limits=limits) as client, ThreadPoolExecutor(PARALLEL) as pool:
        problems = [p for found in pool.map(run, cases) for p in found]
    assert problems == [], problems


def probe(client, base: str, path: str, query: dict, headers: dict, ends: bool) -> list[str]:
    """Open one stream, ask /api/health as it starts, after reading it a while (a finished
    run's to its end) and after the client has gone: what went wrong."""
    wait = ENDS_WITHIN if ends else OPEN_SECONDS
    timeout = httpx.Timeout(10, read=wait)
    problems = []
    with client.stream("GET", path, params=query, headers=headers, timeout=timeout) as response:
        assert response.status_code == 200, (path, query, headers)
        if not healthy(base):
            return ["health timed out as the stream started"]
        sent = read_for(response, wait)
        if ends and (sent is None or b"event: end" not in sent):
            problems.append("did not end")
        if not healthy(base):
            return [*problems, "health timed out while the stream was open"]
    if not healthy(base):
        problems.append("health timed out after the client left")
    return problems
