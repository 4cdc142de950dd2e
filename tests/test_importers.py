"""Importers (issue 40): TensorBoard event folders and SoundSpaces ss_baselines model folders,
written here as their trainers write them (torch's SummaryWriter, the stats files' JSON, torch
checkpoints, habitat's log lines), imported through the CLI and the functions, checked against
what was written: every scalar at its step, Table 1's cells and the paired comparison against
the JSON's per-episode SPL, re-imports, bad input, --follow live over the run's SSE stream."""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
import torch
from scipy import stats as scipy_stats
from test_api_live import live, read_events  # noqa: F401  (the live server fixture)
from torch.utils.tensorboard import SummaryWriter

from backend.cli import main as avnav
from backend.importers import soundspaces, tensorboard
from backend.importers.events import frame
from backend.importers.soundspaces import NO_STEPS
from backend.models import Run

EPISODES = 200
FRAMES_PER_UPDATE = 750  # 150 steps x 5 environments, as AV-Nav on Replica
UPDATES = range(0, 60, 10)  # av_nav's PPO trainer logs every 10 updates
TRAIN = {  # tag -> (our key, value at update u)
    "Environment/Reward": ("train/return", lambda u: 0.5 + u / 100),
    "Environment/SPL": ("train/spl", lambda u: u / 100),
    "Environment/Episode_length": ("train/episode_length", lambda u: 400 - u),
    "Policy/Value_Loss": ("loss/value", lambda u: 1 / (u + 1)),
    "Policy/Action_Loss": ("loss/policy", lambda u: -0.01 * u),
    "Policy/Entropy": ("loss/entropy", lambda u: 1.38 - u / 1000),
    "Policy/Learning_Rate": ("ppo/lr", lambda u: 2.5e-4 * (1 - u / 100)),
}
CHECKPOINTS = (0, 1, 2)  # ckpt.N.pth, every 20 updates
SCENES = [f"apartment_{i}" for i in range(5)]


def f32(value: float) -> float:
    """A value as a simple_value summary stores it (a float32)."""
    return float(np.float32(value))


def episode_spls(method: int, seed: int) -> np.ndarray:
    """Per-episode SPL of a method's seed: shared episode difficulty, the method's shift, the
    seed's noise (seeded: the test sees the same numbers every time)."""
    difficulty = np.random.default_rng(7).uniform(0.1, 0.8, EPISODES)
    noise = np.random.default_rng(100 * method + seed).normal(0, 0.08, EPISODES)
    return np.clip(difficulty + 0.06 * method + noise, 0.0, 1.0).round(6)


def stats_json(spls: np.ndarray) -> dict:
    return {
        f"data/scene_datasets/replica/{SCENES[k % 5]}/habitat/mesh_semantic.ply,{k}": {
            "distance_to_goal": 0.0 if s > 0 else 3.0,
            "normalized_distance_to_goal": 0.0,
            "success": 1.0 if s > 0 else 0.0,
            "spl": float(s),
            "softspl": float(min(1.0, s + 0.05)),
            "na": 20 + k % 7,
            "sna": float(s) * 0.9,
            "reward": 9.5,
            "geodesic_distance": 4.5,
            "euclidean_distance": 3.9,
        }
        for k, s in enumerate(spls)
    }


def write_model_dir(
    d: Path, method: int = 0, seed: int = 0, steps: bool = True, log: bool = True
) -> dict:
    """An ss_baselines model folder: tb/ (training and val curves, val and test stats files),
    data/ckpt.N.pth (with extra_state.step when ``steps``), train.log. What was written."""
    w = SummaryWriter(str(d / "tb"))
    for u in UPDATES:
        for tag, (_, value) in TRAIN.items():
            w.add_scalar(tag, value(u), (u + 1) * FRAMES_PER_UPDATE)
    val = {i: 0.2 + 0.1 * i + 0.01 * method for i in CHECKPOINTS}
    for i, v in val.items():  # _eval_checkpoint: x is the checkpoint's index
        w.add_scalar("val/spl", v, i)
        w.add_scalar("val/success", min(1.0, v + 0.1), i)
        w.add_scalar("val/distance_to_goal", 2.0 - v, i)
    w.close()
    (d / "data").mkdir()
    for i in CHECKPOINTS:
        ckpt = {
            "state_dict": {"actor_critic.w": torch.zeros(4, 3), "actor_critic.b": torch.ones(5)}
        }
        if steps:
            ckpt["extra_state"] = {"step": (20 * i + 1) * FRAMES_PER_UPDATE}
        torch.save(ckpt, d / "data" / f"ckpt.{i}.pth")
    spls = episode_spls(method, seed)
    (d / "tb" / f"test_stats_{seed}.json").write_text(json.dumps(stats_json(spls)))
    (d / "tb" / f"val_stats_{seed}.json").write_text(json.dumps(stats_json(spls[:50] * 0.9)))
    if log:
        lines = [
            f"2024-03-01 10:00:00,000 config: BASE_TASK_CONFIG_PATH: x.yaml\nSEED: {seed}\n"
            "TASK_CONFIG:\n  SEED: 99\nTRAINER_NAME: AVNavTrainer\n"
        ]
        for u in (10, 20, 30):
            lines.append(f"2024-03-01 10:{u:02d}:00,000 update: {u}\tfps: {40 + u / 10:.3f}\t\n")
            lines.append(
                f"2024-03-01 10:{u:02d}:00,001 update: {u}\tenv-time: 1.0s\tpth-time: "
                f"2.0s\tframes: {(u + 1) * FRAMES_PER_UPDATE}\n"
            )
        (d / "train.log").write_text("".join(lines))
    return {"val": val, "spls": spls}


@pytest.fixture(scope="module")
def model_dirs(tmp_path_factory) -> dict[tuple[int, int], tuple[Path, dict]]:
    """Two methods x 3 seeds, each its own model folder, on the same 200 test episodes."""
    root = tmp_path_factory.mktemp("models")
    out = {}
    for method in (0, 1):
        for seed in (0, 1, 2):
            d = root / f"m{method}_s{seed}"
            out[method, seed] = d, write_model_dir(d, method, seed)
    return out


def series(store, run_id: int, key: str) -> list[tuple[int, float]]:
    return [(step, value) for step, _, value in store.series(run_id, key)]


# ---- SoundSpaces ----------------------------------------------------------------------------


def test_two_methods_three_seeds_table_and_compare(client, store, model_dirs, capsys):
    ids = {}
    for (method, seed), (d, _) in model_dirs.items():
        label = ("AV-Nav", "CRFN")[method]
        if method == 0:  # through the CLI, as a user would
            assert (
                avnav(
                    ["import", "soundspaces", str(d), "--set", f"method={label}", "--tag", "study"]
                )
                == 0
            )
            out = capsys.readouterr().out
            assert f"{d}: run " in out and f"{EPISODES + 50:,} episodes" in out
            ids[method, seed] = int(out.split("run ")[1].split(",")[0])
        else:
            report = soundspaces.import_folder(store, d, overrides={"method": label})
            assert report.episodes == EPISODES + 50 and report.created[str(d)]
            ids[method, seed] = report.runs[str(d)]
    # Every training scalar at its step (frames), the val curve at its checkpoint's frames.
    d, written = model_dirs[1, 2]
    run = ids[1, 2]
    for tag, (key, value) in TRAIN.items():
        assert series(store, run, key) == [
            ((u + 1) * FRAMES_PER_UPDATE, f32(value(u))) for u in UPDATES
        ], tag
    assert series(store, run, "val/spl") == [
        ((20 * i + 1) * FRAMES_PER_UPDATE, f32(v)) for i, v in written["val"].items()
    ]
    assert series(store, run, "perf/fps") == [
        ((u + 1) * FRAMES_PER_UPDATE, 40 + u / 10) for u in (10, 20, 30)
    ]
    r = store.get_run(run)
    assert (r.source, r.status, r.seed, r.sounds) == ("soundspaces", "finished", 2, "heard")
    assert r.config["method"] == "CRFN" and "x_axis" not in r.config
    checkpoints = client.get(f"/api/runs/{run}/checkpoints").json()
    assert [c["metrics"] for c in checkpoints] == [
        {"index": float(i), "parameters": 17.0} for i in CHECKPOINTS
    ]
    # Table 1: each cell is the mean of the JSON's per-episode SPL over the method's seeds.
    every = ",".join(str(i) for i in ids.values())
    table = client.get(f"/api/aggregate/table?runs={every}").json()
    rows = {row["label"]: row for row in table["rows"]}
    assert set(rows) == {"AV-Nav", "CRFN"}
    for method, label in enumerate(("AV-Nav", "CRFN")):
        cell = rows[label]["cells"]["heard"]
        spls = [model_dirs[method, s][1]["spls"] for s in (0, 1, 2)]
        assert cell["n"] == 3 and cell["episodes"] == [EPISODES]
        assert cell["spl"] == pytest.approx(100 * np.mean([x.mean() for x in spls]), abs=1e-9)
        assert cell["spl"] == pytest.approx(100 * np.mean(np.concatenate(spls)), abs=1e-9)
    # The comparison: Welch over the seeds' mean SPL on the shared episodes, as stats.compare.
    a = ",".join(str(ids[1, s]) for s in (0, 1, 2))
    b = ",".join(str(ids[0, s]) for s in (0, 1, 2))
    got = client.get(f"/api/compare?a={a}&b={b}")
    assert got.status_code == 200, got.text
    got = got.json()
    runs_a = [100 * model_dirs[1, s][1]["spls"].mean() for s in (0, 1, 2)]
    runs_b = [100 * model_dirs[0, s][1]["spls"].mean() for s in (0, 1, 2)]
    welch = scipy_stats.ttest_ind(runs_a, runs_b, equal_var=False)
    ci = welch.confidence_interval(0.95)
    assert got["episodes"] == EPISODES and got["difference"]["over"] == "seeds"
    assert got["difference"]["mean"] == pytest.approx(np.mean(runs_a) - np.mean(runs_b))
    assert got["difference"]["low"] == pytest.approx(ci.low)
    assert got["difference"]["high"] == pytest.approx(ci.high)
    assert got["p"] == pytest.approx(welch.pvalue)
    assert got["a_runs"] == pytest.approx(runs_a) and got["b_runs"] == pytest.approx(runs_b)
    for pair in got["pairs"]:  # same-seed pairs: paired t over the episodes
        s = pair["seed"]
        diff = 100 * (model_dirs[1, s][1]["spls"] - model_dirs[0, s][1]["spls"])
        assert pair["p"] == pytest.approx(scipy_stats.ttest_1samp(diff, 0.0).pvalue)
    # Episodes: ids pair across methods, fields mapped, unknown ones named once per file.
    first = client.get(f"/api/runs/{run}/episodes?split=test&limit=1").json()["items"][0]
    assert first["episode_id"] == "apartment_0,0" and first["scene_id"] == "apartment_0"
    assert first["num_steps"] == 20 and first["draw"] == 2


def test_a_reimport_finds_the_same_runs_and_adds_nothing(store, model_dirs, tmp_path):
    d, _ = model_dirs[0, 0]
    first = soundspaces.import_folder(store, d, overrides={"method": "AV-Nav"})
    points = sum(len(store.series(first.runs[str(d)], k)) for k in ("train/spl", "val/spl"))
    again = soundspaces.import_folder(store, d, overrides={"method": "AV-Nav"})
    assert again.runs == first.runs and not again.created[str(d)]
    assert (again.points, again.episodes) == (0, 0) and again.points_present == first.points
    assert sum(len(store.series(first.runs[str(d)], k)) for k in ("train/spl", "val/spl")) == points
    assert len(store.episodes(first.runs[str(d)])) == EPISODES + 50
    other = soundspaces.import_folder(store, d, overrides={"method": "something else"})
    assert other.runs == first.runs
    assert any("already imported as run" in line for line in other.skipped)
    tb = tensorboard.import_folder(store, d / "tb")
    tb_again = tensorboard.import_folder(store, d / "tb")
    assert tb_again.runs == tb.runs and tb_again.points == 0 and tb.points > 0
    assert len(store.list_runs()) == 2


def test_checkpoint_index_becomes_frames_only_where_the_checkpoints_say_their_step(store, tmp_path):
    d = tmp_path / "nosteps"
    written = write_model_dir(d, steps=False, log=False)
    report = soundspaces.import_folder(store, d)
    run = store.get_run(report.runs[str(d)])
    assert series(store, run.id, "val/spl") == [(i, f32(v)) for i, v in written["val"].items()]
    assert run.config["x_axis"] == {
        "val/spl": NO_STEPS,
        "val/sr": NO_STEPS,
        "val/distance_to_goal": NO_STEPS,
    }
    assert "seed" in run.config and run.config["seed"] == 0  # the one seed of its stats files
    # One checkpoint lacking its step keeps the index for the whole curve.
    d2 = tmp_path / "onestep"
    write_model_dir(d2, log=False)
    torch.save({"state_dict": {}}, d2 / "data" / "ckpt.1.pth")
    run2 = store.get_run(soundspaces.import_folder(store, d2).runs[str(d2)])
    assert [s for s, _ in series(store, run2.id, "val/spl")] == [0, 1, 2]
    assert run2.config["x_axis"]["val/spl"] == NO_STEPS


def test_the_evaluated_checkpoint_and_the_sounds_a_split_names(client, store, tmp_path):
    d = tmp_path / "unheard"
    write_model_dir(d, log=False)
    tb = d / "tb"
    (tb / "test_stats_0.json").rename(tb / "test_multiple_unheard_stats_0.json")
    (tb / "val_stats_0.json").rename(tb / "val_multiple_unheard_stats_0.json")
    report = soundspaces.import_folder(store, d, overrides={"checkpoint": 2, "method": "X"})
    run = store.get_run(report.runs[str(d)])
    assert run.sounds == "unheard" and "checkpoint" not in run.config
    step = (20 * 2 + 1) * FRAMES_PER_UPDATE  # ckpt.2's extra_state.step
    assert {e.checkpoint_update for e in store.episodes(run.id)} == {step}
    table = client.get(f"/api/aggregate/table?runs={run.id}").json()
    cell = table["rows"][0]["cells"]["unheard"]
    assert cell["checkpoints"] == [step] and cell["episodes"] == [EPISODES]
    # A stats file whose split says other sounds than the run's is left out, named.
    d2 = tmp_path / "mixed"
    write_model_dir(d2, log=False)
    (d2 / "tb" / "val_stats_0.json").rename(d2 / "tb" / "val_multiple_unheard_stats_0.json")
    mixed = soundspaces.import_folder(store, d2, overrides={"sounds": "heard"})
    assert mixed.episodes == EPISODES
    assert any(
        "val_multiple_unheard_stats_0.json: its split says unheard" in line
        for line in mixed.skipped
    )


def test_a_seed_whose_checkpoints_lack_their_step_stays_in_its_method_s_group(store, tmp_path):
    from backend.aggregate import groups

    ids = []
    for seed, steps in ((0, True), (1, False)):
        d = tmp_path / f"s{seed}"
        write_model_dir(d, seed=seed, steps=steps, log=False)
        report = soundspaces.import_folder(store, d, overrides={"method": "AV-Nav"})
        ids.append(report.runs[str(d)])
    runs = [store.get_run(i) for i in ids]
    assert "x_axis" in runs[1].config and "x_axis" not in runs[0].config
    assert [(g.label, len(g.runs)) for g in groups(runs)] == [("AV-Nav", 2)]


def test_a_checkpoint_that_needs_habitat_and_a_damaged_one(store, tmp_path, monkeypatch):
    d = tmp_path / "habitat"
    write_model_dir(d, log=False)
    fake = tmp_path / "fake"
    (fake / "habitat" / "config").mkdir(parents=True)
    (fake / "habitat" / "__init__.py").write_text("")
    (fake / "habitat" / "config" / "__init__.py").write_text("")
    (fake / "habitat" / "config" / "default.py").write_text(
        "class Config(dict):\n    pass\n"  # yacs' CfgNode is a dict, habitat's Config one
    )
    monkeypatch.syspath_prepend(str(fake))
    from habitat.config.default import Config

    torch.save(
        {
            "state_dict": {"w": torch.zeros(2, 2)},
            "config": Config(SEED=3),
            "extra_state": {"step": 12345},
        },
        d / "data" / "ckpt.1.pth",
    )
    for name in [m for m in sys.modules if m.startswith("habitat")]:
        monkeypatch.delitem(sys.modules, name)
    (d / "data" / "ckpt.2.pth").write_bytes(b"not a checkpoint")
    report = soundspaces.import_folder(store, d)
    run = report.runs[str(d)]
    habitat = [line for line in report.skipped if "ckpt.1.pth" in line]
    assert habitat and "habitat.config.default.Config" in habitat[0]
    assert "needs habitat" in habitat[0]
    assert any("ckpt.2.pth: not a readable checkpoint" in line for line in report.skipped)
    # What could be read is used: ckpt.1's step; ckpt.2 has none, so val/* keep the index.
    steps = {c.metrics["index"]: c.update for c in _checkpoints(store, run)}
    assert steps == {0.0: 750, 1.0: 12345, 2.0: 2.0}
    assert store.get_run(run).config["x_axis"]["val/spl"] == NO_STEPS


def _checkpoints(store, run_id):
    from backend import queries

    return queries.checkpoints(store, run_id)


def test_bad_stats_files_are_named_and_the_rest_imported(store, tmp_path):
    d = tmp_path / "bad"
    write_model_dir(d, log=False)
    good = stats_json(episode_spls(0, 0))
    keys = list(good)
    good[keys[3]]["spl"] = math.nan
    text = json.dumps(good)
    # The same episode twice in one object (json.dumps cannot write it: spliced in).
    twice = json.dumps({keys[5]: good[keys[5]]})[1:-1]
    text = text[:-1] + ", " + twice + "}"
    (d / "tb" / "test_stats_0.json").write_text(text)
    (d / "tb" / "val_stats_0.json").write_text("{not json")
    report = soundspaces.import_folder(store, d)
    skipped = "\n".join(report.skipped)
    assert "test_stats_0.json: episode" in skipped and "spl 'nan' is not finite" in skipped
    assert f"{keys[5]!r} appears more than once" in skipped
    assert "val_stats_0.json: not readable as JSON" in skipped
    assert "reward" in skipped and "not stored" in skipped  # fields we have no column for
    assert report.episodes == EPISODES - 2


def test_an_error_part_way_leaves_nothing_of_the_run(store, tmp_path, monkeypatch):
    d = tmp_path / "fails"
    write_model_dir(d, log=False)

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(soundspaces.ingest, "add_episodes", broken)
    with pytest.raises(RuntimeError):
        soundspaces.import_folder(store, d)
    assert store.list_runs() == []
    with store.read() as s:
        assert s.query(Run).count() == 0


def test_mistakes_give_one_line(settings, tmp_path, capsys):
    assert avnav(["import", "soundspaces", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "nowhere: no such folder" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "file").write_text("x")
    assert avnav(["import", "tensorboard", str(tmp_path / "file")]) == 2
    assert "file: not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert avnav(["import", "tensorboard", str(tmp_path / "empty")]) == 2
    assert "no TensorBoard event files" in capsys.readouterr().err
    assert avnav(["import", "soundspaces", str(tmp_path / "empty")]) == 2
    assert "not an ss_baselines model folder" in capsys.readouterr().err
    assert avnav(["import", "soundspaces", str(tmp_path), "--set", "sounds=loud"]) == 2
    assert "heard or unheard" in capsys.readouterr().err
    (tmp_path / "empty" / "tb").mkdir()  # a model folder with nothing in it: no run
    assert avnav(["import", "soundspaces", str(tmp_path / "empty")]) == 1
    err = capsys.readouterr().err
    assert "nothing readable in it: no run made" in err and "nothing imported" in err
    with pytest.raises(SystemExit):
        avnav(["import", "--help"])
    assert "tensorboard" in capsys.readouterr().out


# ---- TensorBoard ----------------------------------------------------------------------------


def test_tensorboard_folders_scalars_hparams_and_bad_values(client, store, tmp_path, capsys):
    root = tmp_path / "logs"
    w = SummaryWriter(str(root / "a"))
    for step in range(0, 100, 7):
        w.add_scalar("loss", 1 / (step + 1), step)
        w.add_scalar("acc", step / 100, step, new_style=True)  # a tensor of the scalars plugin
    w.add_scalar("loss", math.nan, 200)
    w.add_scalar("x" * 120, 1.0, 0)
    w.add_histogram("weights", np.arange(10), 0)
    w.add_hparams({"lr": 0.01, "seed": 3, "optimizer": "adam"}, {"hparam/score": 0.5})
    w.close()
    w = SummaryWriter(str(root / "b"))
    w.add_scalar("loss", 2.0, 5)
    w.close()
    assert avnav(["import", "tensorboard", str(root), "--tag", "tb"]) == 0
    captured = capsys.readouterr()
    assert f"{root}/a: run " in captured.out and f"{root}/b: run " in captured.out
    assert "not finite" in captured.err and "longer than 100 characters" in captured.err
    assert "histogram" in captured.err
    runs = {r.name: r for r in store.list_runs()}
    assert set(runs) == {"a", "b"}  # the add_hparams subfolder is part of a's run
    a = runs["a"]
    assert (a.source, a.status, a.seed, a.tags) == ("tensorboard", "finished", 3, ["tb"])
    assert {k: a.config[k] for k in ("lr", "seed", "optimizer")} == {
        "lr": 0.01,
        "seed": 3,
        "optimizer": "adam",
    }
    assert series(store, a.id, "loss") == [(s, f32(1 / (s + 1))) for s in range(0, 100, 7)]
    assert series(store, a.id, "acc") == [(s, f32(s / 100)) for s in range(0, 100, 7)]
    assert series(store, a.id, "x" * 100) == [(0, 1.0)]
    assert series(store, a.id, "hparam/score") == [(0, 0.5)]
    assert series(store, runs["b"].id, "loss") == [(5, 2.0)]


def test_a_file_cut_mid_record_keeps_what_came_before(store, tmp_path):
    root = tmp_path / "cut"
    w = SummaryWriter(str(root))
    for step in range(50):
        w.add_scalar("loss", float(step), step)
    w.close()
    (path,) = root.glob("events.out.tfevents.*")
    path.write_bytes(path.read_bytes()[:-7])  # killed while writing the last record
    report = tensorboard.import_folder(store, root)
    (run,) = report.runs.values()
    assert series(store, run, "loss") == [(s, float(s)) for s in range(49)]
    assert any(
        path.name in line and "cut in the middle of a frame" in line for line in report.skipped
    )
    # A damaged record ends the file's reading there, named.
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    again = tensorboard.import_folder(store, root)
    assert any("fails its" in line and "checksum" in line for line in again.skipped)
    assert again.runs == report.runs and again.points == 0


def _event(step: int, value: float, tag: str = "loss") -> bytes:
    from tensorboard.compat.proto import event_pb2

    ev = event_pb2.Event(wall_time=time.time(), step=step)
    ev.summary.value.add(tag=tag, simple_value=value)
    return frame(ev.SerializeToString())


def _wait(condition, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_follow_retries_a_record_cut_mid_write(store, tmp_path):
    root = tmp_path / "growing"
    root.mkdir()
    path = root / "events.out.tfevents.1.host.1.0"
    whole = _event(0, 1.0) + _event(1, 2.0)
    path.write_bytes(whole[:-9])  # the writer is in the middle of the second record
    stop = threading.Event()
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(
            report=tensorboard.import_folder(store, root, follow=True, poll_s=0.05, stop=stop)
        )
    )
    thread.start()
    try:
        _wait(lambda: store.list_runs() and store.series(store.list_runs()[0].id, "loss"))
        (run,) = store.list_runs()
        assert run.status == "running" and len(store.series(run.id, "loss")) == 1
        with open(path, "ab") as f:
            f.write(whole[-9:])
        _wait(lambda: len(store.series(run.id, "loss")) == 2)
    finally:
        stop.set()
        thread.join(10)
    assert result["report"].skipped == [] and store.get_run(run.id).status == "finished"


def test_a_cancel_from_the_dashboard_ends_following(store, tmp_path):
    root = tmp_path / "cancelled"
    root.mkdir()
    (root / "events.out.tfevents.1.host.1.0").write_bytes(_event(0, 1.0))
    thread = threading.Thread(
        target=tensorboard.import_folder,
        args=(store, root),
        kwargs={"follow": True, "poll_s": 0.05},
    )
    thread.start()
    _wait(lambda: store.list_runs() and store.list_runs()[0].status == "running")
    (run,) = store.list_runs()
    assert store.request_cancel(run.id) == "running"
    thread.join(10)
    assert not thread.is_alive() and store.get_run(run.id).status == "cancelled"
    assert series(store, run.id, "loss") == [(0, 1.0)]


def test_follow_streams_new_points_live_over_sse(live, tmp_path):  # noqa: F811
    base, store, _ = live
    root = tmp_path / "live"
    w = SummaryWriter(str(root))
    for step in range(3):
        w.add_scalar("train/loss", float(step), step)
    w.flush()
    stop = threading.Event()
    thread = threading.Thread(
        target=tensorboard.import_folder,
        args=(store, root),
        kwargs={"follow": True, "poll_s": 0.1, "stop": stop},
    )
    thread.start()
    try:
        _wait(lambda: store.list_runs() and store.series(store.list_runs()[0].id, "train/loss"))
        (run,) = store.list_runs()

        def write_more():
            for step in range(3, 10):
                w.add_scalar("train/loss", float(step), step)
                w.flush()
                time.sleep(0.1)

        writer = threading.Thread(target=write_more)
        seen: set[int] = set()

        def done(events):
            for name, _, data in events[len(done.read) :]:
                if name == "points":
                    seen.update(p["update"] for p in data if p["key"] == "train/loss")
            done.read = list(events)
            return seen >= set(range(10))

        done.read = []
        with httpx.stream("GET", f"{base}/api/runs/{run.id}/events", timeout=30) as response:
            assert response.status_code == 200
            writer.start()
            read_events(response, done)
        writer.join()
        assert seen >= set(range(10))
        assert store.get_run(run.id).status == "running"
    finally:
        stop.set()
        thread.join(10)
        w.close()
    assert store.get_run(run.id).status == "finished"
    assert series(store, run.id, "train/loss") == [(s, float(s)) for s in range(10)]


def test_a_second_evaluation_of_one_split_and_seed_is_named_not_merged(store, tmp_path):
    d = tmp_path / "two-vals"
    write_model_dir(d, log=False)
    (d / "tb" / "val_telephone_stats_0.json").write_text(json.dumps(stats_json(episode_spls(1, 0))))
    report = soundspaces.import_folder(store, d)
    skipped = "\n".join(report.skipped)
    assert (
        "val_telephone_stats_0.json: val_stats_0.json is this run's val evaluation of seed 0"
        in (skipped)
    )


def test_a_reimport_keeps_each_curve_on_the_axis_it_was_first_imported_on(store, tmp_path):
    d = tmp_path / "growing"
    write_model_dir(d, log=False)
    run = soundspaces.import_folder(store, d).runs[str(d)]
    first = series(store, run, "val/spl")
    assert [s for s, _ in first] == [(20 * i + 1) * FRAMES_PER_UPDATE for i in CHECKPOINTS]
    # A checkpoint being rewritten (no step readable now): nothing lands at its index.
    (d / "data" / "ckpt.1.pth").write_bytes(b"half-writ")
    again = soundspaces.import_folder(store, d)
    assert again.runs[str(d)] == run and again.points == 0
    assert series(store, run, "val/spl") == first
    assert "x_axis" not in store.get_run(run).config
