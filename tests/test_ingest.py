"""Runs trained elsewhere, stored: the client API's checks and idempotence, floor plans, the
client's spool, and the client writing the local database when no server is given."""

import base64
import io
import json
import warnings

import numpy as np
import pytest
from PIL import Image

import avnav
from avnav._spool import LINE_POINTS, Spool
from backend import floor_plans, ingest

OWNER = {"owner": "test:1"}


def open_run(client, key="k-1", **fields) -> int:
    r = client.post("/api/client/runs", json={"key": key, "name": "elsewhere", **OWNER, **fields})
    assert r.status_code == 200, r.text
    return r.json()["id"]


def test_points_are_kept_once_per_key_and_step_and_bad_ones_are_named(client):
    run = open_run(client, config={"seed": 4, "fusion": "crfn", "dataset": "mp3d"})
    points = [["my/loss", s, 1.0 / (s + 1)] for s in range(10)] + [["my/loss", 3, 99.0]]
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "points": points}).json()
    assert (out["points_written"], out["points_present"]) == (10, 1)  # the first of a step stays
    again = client.post(f"/api/runs/{run}/log", json={**OWNER, "points": points}).json()
    assert (again["points_written"], again["points_present"]) == (0, 11)  # a retry: nothing new
    series = client.get(f"/api/runs/{run}/metrics", params={"keys": "my/loss"}).json()["series"]
    assert series[0]["x"] == list(range(10)) and series[0]["y"][3] == pytest.approx(0.25)
    bad = [["ok", 1, 1.0], [7, 1, 1.0], ["ok", -1, 1.0], ["ok", 2, "x"], ["ok", 3, True],
           ["k" * 5000, 1, 1.0], ["ok"], ["ok", 4, 1.0, "noon"]]  # fmt: skip
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "points": bad}).json()
    assert out["points_written"] == 1
    text = "\n".join(out["problems"])
    for said in ("'7': a metric key is a text", "step '-1' is not a whole number",
                 "value 'x' at step 2 is not a number", "value 'True' at step 3",
                 "(5,000 characters): a metric key", "a point is [key, step, value]",
                 "wall_time 'noon' at step 4"):  # fmt: skip
        assert said in text, (said, text)
    detail = client.get(f"/api/runs/{run}").json()
    assert (detail["source"], detail["seed"], detail["dataset"]) == ("client", 4, "mp3d")
    assert detail["update"] == 9  # the run's own count: its last step


def test_episodes_are_checked_and_kept_once(client):
    run = open_run(client)
    episode = {"episode_id": "scene_a,12", "scene_id": "scene_a", "split": "test", "spl": 0.5,
               "success": 1, "trajectory": [[0, 0, 0], [1, 1, 90]], "goal": [1, 1]}  # fmt: skip
    body = {**OWNER, "episodes": [episode, episode]}
    assert client.post(f"/api/runs/{run}/log", json=body).json()["episodes_written"] == 1
    assert client.post(f"/api/runs/{run}/log", json=body).json()["episodes_written"] == 0
    bad = [{"episode_id": "1", "spl": 1.5, "success": 1}, {"episode_id": "2", "success": 0},
           {"episode_id": "3", "spl": 0.1, "success": 0, "split": "dev"},
           {"episode_id": "4", "spl": 0.1, "success": 0, "colour": "red"}]  # fmt: skip
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "episodes": bad}).json()
    assert out["episodes_written"] == 0
    text = "\n".join(out["problems"])
    assert "spl 1.5 is not within [0, 1]" in text and "spl is missing" in text
    assert "split 'dev' is not one of" in text and "unknown fields 'colour'" in text
    rows = client.get(f"/api/runs/{run}/episodes", params={"split": "test"}).json()
    rows = rows["items"]
    assert [(e["episode_id"], e["spl"], e["sna"]) for e in rows] == [("scene_a,12", 0.5, None)]


def test_runs_trained_elsewhere_keep_to_their_own(client):
    run = open_run(client, key="k-own")
    r = client.post("/api/client/runs", json={"key": "k-own", "name": "x", "source": "tensorboard",
                                              **OWNER})  # fmt: skip
    assert r.status_code == 409 and "came from client" in r.json()["detail"]
    assert client.post("/api/client/runs", json={"key": "k-own", "name": "x", **OWNER}).json()[
        "created"] is False  # fmt: skip
    worker = client.post("/api/runs", json={"preset": "smoke"}).json()["ids"][0]
    r = client.post(f"/api/runs/{worker}/log", json={**OWNER, "points": [["a", 1, 1.0]]})
    assert r.status_code == 409 and "only its worker logs to it" in r.json()["detail"]
    assert client.post("/api/runs/999/log", json=OWNER).status_code == 404
    listed = client.get("/api/runs", params={"source": "client"}).json()["items"]
    assert [x["id"] for x in listed] == [run]
    assert worker not in [x["id"] for x in listed]
    r = client.post(f"/api/runs/{run}/finish", json={**OWNER, "status": "done"})
    assert r.status_code == 422
    r = client.post(f"/api/runs/{run}/finish", json={**OWNER, "status": "failed", "error": "OOM"})
    assert (r.json()["status"], r.json()["error"]) == ("failed", "OOM")


def test_a_floor_plan_grid_becomes_the_run_pages_map(client):
    run = open_run(client)
    grid = [[1, 1, 1, 1], [1, 0, 0, 1], [1, 1, 1, 1]]  # a 2-cell room inside walls
    plan = {"scene_id": "apartment_0", "plan": {"grid": grid, "cell": 0.5, "origin": [-1, 2]}}
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "floor_plans": [plan]}).json()
    assert out["problems"] == []
    got = client.get(f"/api/runs/{run}/scenes/apartment_0/plan").json()
    assert got["bounds"] == [-1.0, 2.0, 1.0, 3.5]
    assert got["free"] == [[-0.5, 2.5, 0.5, 3.0]]  # row 1, columns 1-2
    assert client.get(f"/api/runs/{run}/scenes/other/plan").status_code == 404
    bad = {"scene_id": "s", "plan": {"grid": [[0, 1], [0]], "cell": 0.1}}
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "floor_plans": [bad]}).json()
    assert out["problems"] == ["scene s: floor_plan: grid rows must be equally long, "
                               "1,048,576 cells at most"]  # fmt: skip


def test_a_floor_plan_image_has_its_top_row_at_the_largest_y():
    pixels = np.full((4, 6), 255, np.uint8)
    pixels[0, :] = 0  # a dark top row: a wall along the top
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    plan = floor_plans.from_client(
        "s", {"image": base64.b64encode(buffer.getvalue()).decode(), "bounds": [0, 0, 3, 2]}
    )
    assert plan["walls"] == [(0.0, 1.5, 3.0, 2.0)]
    for wrong, said in (
        ({"image": "not base64!", "bounds": [0, 0, 1, 1]}, "not a base64 PNG"),
        ({"image": "", "bounds": [0, 0, -1, 1]}, "x1 > x0"),
        ({"grid": [[0]], "cell": -1}, "cell must be positive"),
        ({"grid": [[0]], "cell": 1, "image": "x"}, "either grid"),
    ):
        with pytest.raises(ingest.IngestError, match=said):
            floor_plans.from_client("s", wrong)


def test_a_spool_cuts_a_burst_into_short_lines_and_skips_a_torn_one(tmp_path):
    spool = Spool.create(tmp_path / "r", {"key": "r", "name": "r"})
    spool.append({"points": [["a", i, 1.0] for i in range(2 * LINE_POINTS + 10)]})
    spool.append({"finish": {"status": "finished"}})
    lines = spool.log_path.read_text().splitlines()
    assert [len(json.loads(x).get("points", ())) for x in lines] == [5000, 5000, 10, 0]
    with open(spool.log_path, "a") as f:
        f.write('{"points": [["a", 99')  # a killed writer's last line
    batches = list(spool.unsent(most_points=6000))
    assert [sum(len(r.get("points", ())) for r in b) for b, _ in batches] == [10_000, 10]
    assert batches[-1][1] == len("\n".join(lines)) + 1  # the torn line is not sent
    spool.mark_sent(batches[0][1])
    assert [len(b) for b, _ in spool.unsent()] == [2]


def test_without_a_server_the_client_writes_the_local_database(client, monkeypatch, tmp_path):
    monkeypatch.delenv("AVNAV_URL", raising=False)
    with avnav.init(name="on my laptop", config={"seed": 2}, spool=tmp_path / "spool") as run:
        for step in range(50):
            run.log({"train/spl": step / 50, "custom/thing": step}, step=step * 10)
        run.log_episode("val", "7", {"spl": 0.3, "sr": 1}, scene="room",
                        trajectory=[(0, 0, 0)], floor_plan={"grid": np.eye(3), "cell": 1.0,
                                                             "origin": (0, 0)})  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            run.log({"train/spl": 1.0}, step=500)
    detail = client.get(f"/api/runs/{run.id}").json()
    assert (detail["status"], detail["source"], detail["seed"]) == ("finished", "client", 2)
    keys = client.get(f"/api/runs/{run.id}/metrics/keys").json()
    assert set(keys) >= {"train/spl", "custom/thing"}
    assert client.get(f"/api/runs/{run.id}/scenes/room/plan").status_code == 200
    assert not (tmp_path / "spool").exists()  # all stored: nothing left to sync


def test_a_paired_comparison_needs_shared_episodes_of_one_dataset(client):
    def run(key, dataset, ids, seed):
        rid = open_run(client, key=key, config={"method": key[:1], "seed": seed,
                                                "dataset": dataset})  # fmt: skip
        episodes = [{"episode_id": i, "spl": 0.5, "success": 1} for i in ids]
        client.post(f"/api/runs/{rid}/log", json={**OWNER, "episodes": episodes})
        return str(rid)

    a = ",".join(run(f"a{s}", "mp3d", ["1", "2", "3"], s) for s in range(2))
    b = ",".join(run(f"b{s}", "mp3d", ["7", "8"], s) for s in range(2))
    c = ",".join(run(f"c{s}", "replica", ["1", "2", "3"], s) for s in range(2))
    r = client.get("/api/compare", params={"a": a, "b": b})
    assert r.status_code == 409 and "share no evaluated episode" in r.json()["detail"]
    r = client.get("/api/compare", params={"a": a, "b": c})
    assert r.status_code == 409 and "mix datasets: mp3d (runs" in r.json()["detail"]
    same = ",".join(run(f"d{s}", "mp3d", ["1", "2", "3"], s) for s in range(2))
    assert client.get("/api/compare", params={"a": a, "b": same}).json()["difference"]["mean"] == 0


def test_a_run_trained_elsewhere_travels_as_a_bundle(client, tmp_path):
    from backend.bundles import export_runs, import_bundles
    from backend.store import Store

    run = open_run(client, key="k-bundle", config={"method": "SAVi", "seed": 1, "x": [1, 2]})
    points = [["my/loss", s, 1.0 / (s + 1)] for s in range(30)]
    episodes = [{"episode_id": str(i), "spl": 0.25 * i, "success": 1} for i in range(3)]
    client.post(f"/api/runs/{run}/log", json={**OWNER, "points": points, "episodes": episodes})
    client.post(f"/api/runs/{run}/finish", json={**OWNER, "status": "finished"})
    (bid,) = export_runs(client.app.state.store, [run], tmp_path / "bundles")
    other = Store(f"sqlite:///{tmp_path / 'other.db'}")
    (copy,) = import_bundles(other, tmp_path / "bundles").imported.values()
    got = other.get_run(copy)
    assert (got.source, got.external_id, got.seed, got.config["x"]) == ("client", None, 1, [1, 2])
    assert other.get_run(copy).name == "elsewhere"
    from backend import aggregate

    assert aggregate.run_result(other, got, "test")["spl"] == pytest.approx(
        0.25
    )  # mean of 0, .25, .5


class Picky:
    """A store that refuses with ``status`` the first ``times`` log calls, then takes them."""

    def __init__(self, status: int, times: int = 1):
        self.status, self.times, self.logged, self.finished = status, times, [], []

    def describe(self):
        return "picky"

    def open(self, spec):
        return {"id": 1, "status": "running", "cancel_requested": False}

    def log(self, run_id, body):
        from avnav._transport import Refused

        if self.times and body.get("points"):
            self.times -= 1
            raise Refused(f"refused ({self.status})", self.status)
        self.logged.append(body)
        return {"status": "running", "cancel_requested": False, "problems": []}

    def finish(self, run_id, body):
        self.finished.append(body)
        return {}


def spooled(tmp_path, points: int = 30_000) -> Spool:
    spool = Spool.create(tmp_path / "r", {"key": "r", "name": "r"})
    spool.append({"points": [["a", i, 1.0] for i in range(points)], "episodes": [],
                  "floor_plans": []})  # fmt: skip
    spool.append({"finish": {"status": "finished", "error": None}})
    return spool


def test_a_batch_refused_for_who_sends_it_stays_in_the_spool(tmp_path):
    from avnav._sender import Sender
    from avnav._transport import Refused

    spool, store = spooled(tmp_path), Picky(401)
    sender = Sender(spool, store, "me")
    with pytest.raises(Refused):  # a wrong token: said, and nothing is marked sent
        sender.send()
    assert spool.sent() == 0 and store.logged == []
    assert sender.send() == 30_000 and sender.finished  # the token mended: everything goes
    assert sum(len(b["points"]) for b in store.logged) == 30_000


def test_a_proxy_s_size_limit_halves_the_batches_and_loses_nothing(tmp_path):
    from avnav._sender import Sender

    spool, store = spooled(tmp_path), Picky(413, times=2)
    sender = Sender(spool, store, "me")
    assert sender.send() == 30_000 and sender.most_points == 5_000
    assert max(len(b["points"]) for b in store.logged) <= 5_000
    assert sorted(p[1] for b in store.logged for p in b["points"]) == list(range(30_000))


def test_a_restarted_script_does_not_glue_its_first_line_to_a_torn_one(tmp_path):
    spool = Spool.create(tmp_path / "r", {"key": "r", "name": "r"})
    spool.append({"points": [["a", 1, 1.0]]})
    spool.close()
    with open(spool.log_path, "a") as f:
        f.write('{"points": [["a", 2')  # killed mid-line
    again = Spool(spool.folder)
    again.append({"points": [["a", 3, 1.0], ["a", 4, 1.0]]})
    steps = [p[1] for batch, _ in again.unsent() for r in batch for p in r["points"]]
    assert steps == [1, 3, 4]


def test_bad_values_are_refused_when_logged_not_lost_in_the_background(tmp_path, monkeypatch):
    monkeypatch.delenv("AVNAV_URL", raising=False)
    with pytest.raises(ValueError, match="config: Out of range float values"):
        avnav.init(name="x", config={"max_grad_norm": float("inf")}, url="http://127.0.0.1:9")
    run = avnav.init(name="x", url="http://127.0.0.1:9", spool=tmp_path / "spool")
    run.log({"a": 1.0}, step=1)
    with pytest.raises(ValueError, match="episode '3'.*finite"):
        run.log_episode("val", "3", {"spl": float("nan"), "success": 1})
    with pytest.raises(ValueError, match="scene 'mp3d/17DRP' must be 1 to 128"):
        run.log_episode("val", "4", {"spl": 0.5, "success": 1}, scene="mp3d/17DRP",
                        floor_plan={"grid": [[0]], "cell": 1.0})  # fmt: skip
    run.log_episode("val", "5", {"spl": 0.5, "success": 1})
    run.finish(timeout=1)  # nothing listens at port 9: all of it stays in the spool
    lines = [json.loads(x) for x in (run.spool_folder / "log.jsonl").read_text().splitlines()]
    assert [p[1] for x in lines for p in x.get("points", ())] == [1]
    assert [e["episode_id"] for x in lines for e in x.get("episodes", ())] == ["5"]


def test_avnav_sync_leaves_a_live_script_s_spool_alone(tmp_path, monkeypatch, client):
    run = avnav.init(name="live", url="http://127.0.0.1:9", spool=tmp_path / "spool")
    run.log({"a": 1.0}, step=1)
    rows = avnav.sync(tmp_path / "spool", url=str(client.base_url) + "x")  # never reached
    assert rows == [{"spool": str(run.spool_folder), "run": None, "points": 0, "gone": None,
                     "busy": True}]  # fmt: skip
    assert run.spool_folder.exists()
    run.finish(timeout=1)


def test_repeated_evaluations_are_kept_by_checkpoint_and_repeats_are_counted(client):
    run = open_run(client)

    def log(checkpoint):
        episode = {"episode_id": "e1", "spl": 0.1 * checkpoint, "success": 1, "split": "val",
                   "checkpoint_update": checkpoint}  # fmt: skip
        return client.post(f"/api/runs/{run}/log", json={**OWNER, "episodes": [episode]}).json()

    assert log(1)["episodes_written"] == 1 and log(2)["episodes_written"] == 1
    again = log(2)
    assert (again["episodes_written"], again["episodes_present"]) == (0, 1)
    checks = client.get(f"/api/runs/{run}/evaluations").json()
    assert [(c["update"], c["spl"]) for c in checks] == [(1, pytest.approx(10)),
                                                        (2, pytest.approx(20))]  # fmt: skip


def test_numbers_past_what_the_columns_hold_are_named_not_a_500(client):
    run = open_run(client)
    huge = "1" + "0" * 400  # a number JSON may carry and no float holds
    body = (
        f'{{"owner": "o", "points": [["a", 1, {huge}], ["a", 2, 1.5]], "episodes": ['
        '{"episode_id": "1", "spl": 0.5, "success": 1, "num_steps": 3000000000}, '
        f'{{"episode_id": "2", "spl": 0.5, "success": 1, "trajectory": [[{huge}, 0, 0]]}}]}}'
    )
    r = client.post(f"/api/runs/{run}/log", content=body,
                    headers={"Content-Type": "application/json"})  # fmt: skip
    assert r.status_code == 200, r.text
    out = r.json()
    assert (out["points_written"], out["episodes_written"]) == (1, 0)
    text = " ".join(out["problems"])
    assert "is not finite" in text and "num_steps '3000000000' is not from 0 to" in text
    assert "trajectory has a point that is not 3 finite numbers" in text
    checkers = [[(i + j) % 2 for i in range(600)] for j in range(600)]
    plan = {"scene_id": "noise", "plan": {"grid": checkers, "cell": 0.1}}
    out = client.post(f"/api/runs/{run}/log", json={**OWNER, "floor_plans": [plan]}).json()
    assert "runs of equal cells along its rows, at most 100,000" in out["problems"][0]
