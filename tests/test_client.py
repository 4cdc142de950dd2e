"""The ``avnav`` client end to end: a training script in its own process logs to a live server
with a token; the server dies and comes back, or is down from the start (then ``avnav sync``);
every point arrives exactly once. Also what a script sees of cancels, crashes and bad values."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
import warnings

import httpx
import pytest
import uvicorn
from test_dashboard import free_port, wait_healthy
from test_worker import ROOT

import avnav
from backend import cli
from backend.api.app import create_app
from backend.settings import load_settings

TOKEN = "client-test-token-0123456789abcdef"
KEYS = ("train/spl", "fusion/beta_v", "my/loss", "my/lr", "perf/fps")
STEPS = 2_000  # x 5 keys: 10,000 points
EPISODES = 50

# A training script: logs STEPS steps of KEYS (slowly enough that a server restart falls in the
# middle), an episode every STEPS / EPISODES steps, says when it is half-way, then finishes.
SCRIPT = textwrap.dedent(
    """
    import sys, time, avnav
    keys, steps, episodes, half, wait = {keys!r}, {steps}, {episodes}, sys.argv[1], {wait}
    run = avnav.init(name="client-test", config={{"fusion": "crfn", "seed": 3, "lr": 2.5e-4}},
                     tags=["cluster"], key=sys.argv[2])
    every = steps // episodes
    for step in range(steps):
        run.log({{k: step * 0.001 + i for i, k in enumerate(keys)}}, step=step * 128)
        if step % every == every - 1:
            run.log_episode(split="test", episode_id=str(step // every), scene="apartment_0",
                            metrics={{"spl": (step % 7) / 7, "success": step % 2}},
                            trajectory=[(0.0, 0.0, 0.0), (1.0, 0.5, 90.0)], goal=(1.0, 0.5))
        if step == steps // 2:
            open(half, "w").close()
        if step % 20 == 0:
            time.sleep(wait)
    run.finish(timeout={finish_timeout})
    print(run.spool_folder)
    """
)


def script(tmp_path, wait: float, finish_timeout: float) -> str:
    path = tmp_path / "train.py"
    text = SCRIPT.format(keys=KEYS, steps=STEPS, episodes=EPISODES, wait=wait,
                         finish_timeout=finish_timeout)  # fmt: skip
    path.write_text(text)
    return str(path)


class Server:
    """``avnav serve`` with a token, in its own process (so it can be killed)."""

    def __init__(self, tmp_path, port: int | None = None):
        self.db = tmp_path / "experiments.db"
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "AVNAV_DATABASE_URL": f"sqlite:///{self.db}",
                    "AVNAV_RUNS": str(tmp_path / "runs"), "AVNAV_VIEWER_PORT": "off",
                    "AVNAV_TOKEN": TOKEN}  # fmt: skip
        self.process = None

    def start(self):
        self.process = subprocess.Popen(
            [sys.executable, "-m", "backend", "serve", "--port", str(self.port)],
            cwd=ROOT, env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
        )  # fmt: skip
        wait_healthy(self.url)

    def kill(self):
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)

    def stop(self):
        if self.process and self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=30)


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path)
    yield s
    s.stop()


def client_env(server: Server, tmp_path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVNAV_")}
    env.update(AVNAV_URL=server.url, AVNAV_TOKEN=TOKEN, AVNAV_SPOOL=str(tmp_path / "spool"),
               PYTHONPATH=str(ROOT))  # fmt: skip
    return env


def stored(db) -> tuple[list, list, list]:
    """(runs, points, episodes) as the database has them."""
    with sqlite3.connect(db) as c:
        runs = c.execute("select id, status, source, seed, fusion, error from runs").fetchall()
        points = c.execute('select key, "update", value from metric_points').fetchall()
        episodes = c.execute("select episode_id, spl, success, split from episodes").fetchall()
    return runs, points, episodes


def assert_exactly_once(db):
    runs, points, episodes = stored(db)
    assert [(r[1], r[2], r[3], r[4]) for r in runs] == [("finished", "client", 3, "crfn")]
    want = {(k, step * 128) for step in range(STEPS) for k in KEYS}
    have = [(k, s) for k, s, _ in points]
    assert len(have) == len(want) == 10_000  # nothing twice
    assert set(have) == want  # nothing lost
    values = {(k, s): v for k, s, v in points}
    assert values[("my/loss", 1999 * 128)] == pytest.approx(1.999 + 2)
    assert sorted(int(e[0]) for e in episodes) == list(range(EPISODES))


def test_import_avnav_needs_no_torch_nor_the_backend():
    code = (
        "import avnav, sys; assert 'torch' not in sys.modules; "
        "assert not [m for m in sys.modules if m.split('.')[0] in ('backend', 'numpy', 'trainer')]"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60)


def test_every_point_arrives_once_across_a_server_kill_and_restart(server, tmp_path):
    server.start()
    half = tmp_path / "half"
    train = subprocess.Popen(
        # ~5 s of logging after half-way: the kill lands mid-run also on a loaded machine.
        [sys.executable, script(tmp_path, wait=0.1, finish_timeout=120), str(half), "k-restart"],
        env=client_env(server, tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    deadline = time.time() + 120
    while not half.exists():
        assert train.poll() is None and time.time() < deadline, train.stderr.read()
        time.sleep(0.05)
    server.kill()  # mid-way: some points sent, some in flight, the rest still to log
    time.sleep(2.0)
    server.start()  # the same port, the same database
    out, err = train.communicate(timeout=180)
    assert train.returncode == 0, err
    assert "cannot be reached" in err  # the script was told, and went on
    assert_exactly_once(server.db)
    assert not os.path.exists(out.strip())  # all acknowledged: the spool is gone


def test_a_server_down_from_the_start_gets_everything_from_avnav_sync(server, tmp_path, capsys):
    half = tmp_path / "half"
    train = subprocess.run(
        [sys.executable, script(tmp_path, wait=0.0, finish_timeout=1), str(half), "k-offline"],
        env=client_env(server, tmp_path), capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr
    spool = train.stdout.strip()
    assert f"avnav sync {spool}" in train.stderr  # the script says how to send it
    server.start()
    os.environ["AVNAV_TOKEN"] = TOKEN
    try:
        assert cli.main(["sync", str(tmp_path / "spool"), "--url", server.url, "--json"]) == 0
    finally:
        del os.environ["AVNAV_TOKEN"]
    rows = json.loads(capsys.readouterr().out.splitlines()[0])
    assert [r["points"] for r in rows] == [10_000]
    assert_exactly_once(server.db)
    assert not os.path.exists(spool)


@pytest.fixture
def live(tmp_path, monkeypatch):
    """The API in this process (uvicorn in a thread), with a token and a 4 s heartbeat timeout."""
    monkeypatch.setenv("AVNAV_DATABASE_URL", f"sqlite:///{tmp_path / 'experiments.db'}")
    monkeypatch.setenv("AVNAV_RUNS", str(tmp_path / "runs"))
    monkeypatch.setenv("AVNAV_VIEWER_PORT", "off")
    monkeypatch.setenv("AVNAV_TOKEN", TOKEN)
    monkeypatch.setenv("AVNAV_HEARTBEAT_TIMEOUT", "4")
    monkeypatch.setenv("AVNAV_SPOOL", str(tmp_path / "spool"))
    app = create_app(load_settings())
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    base = f"http://127.0.0.1:{port}"
    api = httpx.Client(
        base_url=base,
        headers={"Authorization": f"Bearer {TOKEN}", "X-AVNav-Client": "test"},
        timeout=30,
    )
    yield base, api
    api.close()
    server.should_exit = True
    thread.join(timeout=10)


def wait_for(what, timeout: float = 20.0):
    deadline = time.time() + timeout
    while not (value := what()):
        assert time.time() < deadline, "timed out"
        time.sleep(0.1)
    return value


def test_a_cancel_reaches_the_script_and_a_resume_is_refused(live):
    base, api = live
    run = avnav.init(name="cancel me", config={"seed": 1}, url=base)
    run.log({"my/loss": 1.0}, step=0)
    run_id = wait_for(lambda: run.id)
    assert api.get(f"/api/runs/{run_id}").json()["source"] == "client"
    assert api.post(f"/api/runs/{run_id}/cancel").status_code == 200
    step = 1
    while not run.cancel_requested:  # a cooperative script: stops at its next check
        run.log({"my/loss": 1.0 / step}, step=step)
        step += 1
        time.sleep(0.05)
        assert step < 400, "the cancel never reached the script"
    run.finish("cancelled")
    detail = api.get(f"/api/runs/{run_id}").json()
    assert detail["status"] == "cancelled"
    r = api.post(f"/api/runs/{run_id}/resume")
    assert r.status_code == 409 and "elsewhere" in r.json()["detail"]
    # Its points are there: the first and the last logged before the cancel was seen.
    series = api.get(f"/api/runs/{run_id}/metrics", params={"keys": "my/loss"}).json()["series"]
    assert series[0]["count"] == step and series[0]["x"][:2] == [0, 1]


def test_an_exception_in_with_fails_the_run_with_its_reason(live):
    base, api = live
    with pytest.raises(RuntimeError), avnav.init(name="boom", url=base) as run:
        run.log({"train/spl": 0.5}, step=10)
        raise RuntimeError("out of GPU memory at update 12")
    detail = api.get(f"/api/runs/{run.id}").json()
    assert detail["status"] == "failed"
    assert detail["error"] == "RuntimeError: out of GPU memory at update 12"


def test_a_killed_script_is_marked_crashed_after_the_heartbeat_timeout(live, tmp_path):
    base, api = live
    code = (
        "import os, time, avnav\n"
        f"run = avnav.init(name='killed', url={base!r}, token={TOKEN!r})\n"
        "run.log({'my/loss': 1.0}, step=0)\n"
        "while run.id is None: time.sleep(0.05)\n"
        "print(run.id, flush=True)\n"
        "os.kill(os.getpid(), 9)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("AVNAV_URL", "AVNAV_TOKEN")}
    out = subprocess.run([sys.executable, "-c", code], env={**env, "PYTHONPATH": str(ROOT)},
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    run_id = int(out.stdout.split()[0])
    assert api.get(f"/api/runs/{run_id}").json()["status"] == "running"
    detail = wait_for(
        lambda: (d := api.get(f"/api/runs/{run_id}").json())["status"] == "failed" and d
    )
    assert detail["error"].startswith("crashed:") and "finish()" in detail["error"]


def test_bad_values_are_named_by_the_client_and_by_the_server(live):
    base, api = live
    run = avnav.init(name="bad values", url=base)
    with pytest.raises(ValueError, match=r"10,000,000 chars"):
        run.log({"k" * 10_000_000: 1.0}, step=0)
    with pytest.raises(TypeError, match="'my/loss' at step 0: 'high' is not a number"):
        run.log({"my/loss": "high"}, step=0)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        run.log({"my/loss": float("nan")}, step=1)
        run.log({"my/loss": 2.0}, step=5)
        run.log({"my/loss": 3.0}, step=4)
    said = [str(w.message) for w in seen]
    assert any("value nan at step 1 is not finite" in s for s in said), said
    assert any("step 4 goes back (its last step was 5)" in s for s in said), said
    run.finish()
    detail = api.get(f"/api/runs/{run.id}").json()
    assert detail["status"] == "finished"
    # What another client could send without these checks: the server names it, keeps the rest.
    body = (
        '{"owner": "raw", "points": [["ok", 10, 1.5], ["ok", 11, NaN], ["%s", 1, 1.0], '
        '["ok", -3, 1.0]]}' % ("x" * 10_000_000)
    )
    r = api.post(f"/api/runs/{run.id}/log", content=body,
                 headers={"Content-Type": "application/json"})  # fmt: skip
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["points_written"] == 1
    text = " ".join(out["problems"])
    assert "'ok'" in text and "11" in text and "not finite" in text
    assert "10,000,000 characters" in text and len(text) < 2_000  # named, not echoed
    assert "-3" in text
