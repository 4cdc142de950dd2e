"""Training end to end through the CLI: smoke run, recording, kill and resume, Ctrl-C, eval."""

import json
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import rerun as rr
import torch

from trainer.checkpoint import load_checkpoint
from trainer.hardware import native_bf16
from trainer.tracking import METRICS, read_jsonl

ROOT = Path(__file__).resolve().parents[1]


def avnav(*args, **kwargs):
    return subprocess.run(
        [sys.executable, "-m", "trainer", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        **kwargs,
    )


def start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "trainer", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def scalar_series(rrd: Path, entity: str) -> list[int]:
    """The update indices of an entity's scalar rows in a recording."""
    updates = []
    for chunk in rr.chunk.RrdReader(rrd).stream():
        if chunk.entity_path == entity and not chunk.is_static:
            updates += chunk.to_record_batch().column("update").to_pylist()
    return sorted(updates)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    r = avnav("train", "--preset", "smoke", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    return out, r


def test_smoke_run_writes_a_readable_recording(smoke_run):
    out, r = smoke_run
    assert "finished 3 updates" in r.stdout
    lines = read_jsonl(out / "metrics.jsonl")
    assert [line["update"] for line in lines if "loss/value" in line] == [1, 2, 3]
    assert {"fusion/beta_v", "fusion/beta_a", "train/return", "perf/fps", "ppo/approx_kl"} <= set(
        lines[0]
    )
    assert any("val/spl" in line for line in lines)
    # Every key it logged is in the metric catalog the API and the dashboard read.
    assert {k for line in lines for k in line if "/" in k} <= set(METRICS)
    # An update's time splits into its rollout and its PPO update: together, its frames / fps.
    for line in (x for x in lines if "perf/fps" in x):
        rollout, learn = line["perf/rollout_seconds"], line["perf/update_seconds"]
        assert rollout > 0 and learn > 0
        assert rollout + learn == pytest.approx(2 * 8 / line["perf/fps"], rel=1e-6)
    assert scalar_series(out / "recording.rrd", "/fusion/beta_v") == [1, 2, 3]
    assert json.loads((out / "status.json").read_text())["status"] == "finished"
    assert (out / "checkpoints" / "best.pt").is_file()
    # The run records its precision where it is read back (fp32 by default).
    assert json.loads((out / "config.json").read_text())["precision"] == "fp32"
    assert load_checkpoint(out / "checkpoints" / "best.pt")["config"]["precision"] == "fp32"


def test_auto_precision_is_resolved_from_the_cpu_and_recorded(tmp_path):
    r = avnav("train", "--preset", "smoke", "--set", "num_updates=1", "--set", "precision=auto",
              "--out", str(tmp_path))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    expected = "bf16" if native_bf16(torch.device("cpu")) else "fp32"
    assert json.loads((tmp_path / "config.json").read_text())["precision"] == expected
    assert load_checkpoint(tmp_path / "checkpoints" / "best.pt")["config"]["precision"] == expected


def test_eval_and_modality_probe_of_a_checkpoint(smoke_run):
    out, _ = smoke_run
    ckpt = out / "checkpoints" / "best.pt"
    r = avnav("eval", "--checkpoint", str(ckpt), "--episodes", "4", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout)
    assert summary["episodes"] == 4 and 0 <= summary["spl"] <= 1 and "sr_ci95" in summary
    r = avnav(
        "eval", "--checkpoint", str(ckpt), "--episodes", "2", "--blank", "audio", "--split", "test"
    )
    assert r.returncode == 0 and "audio blanked" in r.stdout


def test_kill_and_resume_leaves_no_gap_and_no_duplicate(tmp_path):
    out = tmp_path / "run"
    args = [
        "--preset",
        "smoke",
        "--set",
        "num_updates=24",  # killed at update 7 or soon after: room for a late kill under load
        "--set",
        "checkpoint_interval=3",
        "--set",
        "rollout_steps=4",
        "--out",
        str(out),
    ]
    proc = start("train", *args)
    deadline = time.time() + 300
    while time.time() < deadline:
        done = [
            line["update"] for line in read_jsonl(out / "metrics.jsonl") if "loss/value" in line
        ]
        if len(done) >= 7:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = max(done)
    assert killed_at < 24
    r = avnav("train", "--resume", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    updates = [line["update"] for line in read_jsonl(out / "metrics.jsonl") if "loss/value" in line]
    assert updates == list(range(1, 25))
    steps = [
        line["env_steps"] for line in read_jsonl(out / "metrics.jsonl") if "loss/value" in line
    ]
    assert steps == [2 * 4 * u for u in range(1, 25)]  # 2 envs x 4 steps per update
    series = scalar_series(out / "recording.rrd", "/train/episodes")
    assert series == list(range(1, 25)), Counter(series)


def test_ctrl_c_checkpoints_and_resume_finishes(tmp_path):
    out = tmp_path / "run"
    proc = start("train", "--preset", "smoke", "--set", "num_updates=30", "--out", str(out))
    deadline = time.time() + 300
    while time.time() < deadline and len(read_jsonl(out / "metrics.jsonl")) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr[-2000:]
    assert "resume with: avnav train --resume" in stdout
    stopped = max(line["update"] for line in read_jsonl(out / "metrics.jsonl"))
    assert (out / "checkpoints" / f"ckpt_{stopped:06d}.pt").is_file()
    r = avnav("train", "--resume", str(out), "--set", "num_updates=" + str(stopped + 1))
    assert r.returncode == 0, r.stderr[-2000:]
    assert max(line["update"] for line in read_jsonl(out / "metrics.jsonl")) == stopped + 1


def test_bad_input_fails_before_training(tmp_path, smoke_run):
    r = avnav("train", "--preset", "smoke", "--set", "fusion=nope", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and "fusion" in r.stderr and "Traceback" not in r.stderr
    r = avnav("train", "--preset", "smoke", "--set", "beta_init=-1", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "beta_init" in r.stderr
    r = avnav("train", "--preset", "smoke", "--set", "colour=red", "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "colour" in r.stderr
    r = avnav("train", "--preset", "nope")
    assert r.returncode == 2 and "preset 'nope' is unknown" in r.stderr
    # A checkpoint of another network cannot be resumed into a different one.
    out, _ = smoke_run
    other = tmp_path / "other"
    other.mkdir()
    (other / "checkpoints").mkdir()
    (other / "checkpoints" / "ckpt_000003.pt").write_bytes(
        (out / "checkpoints" / "ckpt_000003.pt").read_bytes()
    )
    config = json.loads((out / "config.json").read_text()) | {"fusion": "concat"}
    (other / "config.json").write_text(json.dumps(config))
    r = avnav("train", "--resume", str(other))
    assert r.returncode == 2 and "fusion" in r.stderr and "different network" in r.stderr
    assert not (other / "metrics.jsonl").exists() or not read_jsonl(other / "metrics.jsonl")


def test_a_run_says_what_it_is_doing(tmp_path):
    """The phases a run reports (shown by the dashboard while it sits at an update): building,
    training, each val check, the test and each probe, in that order."""
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink, phase_text
    from trainer.train import train

    class Phases(JsonlSink):
        def __init__(self, out):
            super().__init__(out)
            self.phases: list[str] = []
            self.etas: list[tuple[str, float | None]] = []  # (phase, ETA) as each status says

        def set_status(self, status, **info):
            if status == "running":
                self.etas.append((info.get("phase"), info.get("eta_seconds")))
            if "phase" in info:  # as the dashboard's phase line reads it
                count = {k: info[k] for k in ("episodes_done", "episodes_total") if k in info}
                phase = phase_text(info["phase"], **count)
                if not self.phases or self.phases[-1] != phase:
                    self.phases.append(phase)
            super().set_status(status, **info)

    config = preset_config("smoke", num_updates=4, eval_interval=2, eval_episodes=2,
                           test_episodes=2, probe="shuffle")  # fmt: skip
    tracker = Phases(tmp_path)
    assert train(config, tmp_path, tracker).status == "finished"
    best = load_checkpoint(tmp_path / "checkpoints" / "best.pt")["update"]
    # Evaluations also count their episodes as they go; each ends at its total.
    counted = [p for p in tracker.phases if p.endswith(" episodes")]
    assert "val check of update 2: 2 / 2 episodes" in counted
    assert f"test: best val checkpoint (update {best}): 2 / 2 episodes" in counted
    assert [p for p in tracker.phases if p not in counted] == [
        "building scenes, episodes and the networks",
        "training",
        "val check of update 2",
        "training",
        "val check of update 4",
        f"test: best val checkpoint (update {best})",
        f"modality probe (audio blanked): best val checkpoint (update {best})",
        f"modality probe (visual blanked): best val checkpoint (update {best})",
        "finishing",  # the last update's own report, once its evaluations are in
    ]
    # The ETA (trainer/time_left.py): none until an update is timed, a time left after every
    # report once an evaluation has been (at the latest), nothing left once they are all in.
    assert [eta for _, eta in tracker.etas[:2]] == [None, None]  # building, training
    first_check = next(i for i, (p, _) in enumerate(tracker.etas) if p.startswith("val check"))
    timed = [eta for _, eta in tracker.etas[first_check + 1 :]]
    assert all(isinstance(eta, float) and eta >= 0 for eta in timed)
    assert tracker.etas[-1] == ("finishing", 0.0)
    assert any(eta > 0 for phase, eta in tracker.etas if phase.startswith("modality probe"))
