"""Deterministic evaluation, exact resume, the test-split result and the modality probe."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from trainer.checkpoint import load_policy
from trainer.evaluate import Blanker, evaluate
from trainer.presets import preset_config
from trainer.tracking import WALL_CLOCK, JsonlSink, read_jsonl
from trainer.train import train

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def smoke_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke-eval")
    sink = JsonlSink(out)
    train(preset_config("smoke"), out, sink)
    sink.close()
    return out


def eval_in_fresh_process(ckpt: Path, records: Path, threads: int, *args) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    r = subprocess.run(
        [sys.executable, "-m", "trainer", "eval", "--checkpoint", str(ckpt), "--json"]
        + ["--records", str(records), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def test_one_checkpoint_gives_identical_records_in_any_process(smoke_checkpoint, tmp_path):
    ckpt = smoke_checkpoint / "checkpoints" / "best.pt"
    args = ("--split", "val", "--episodes", "6", "--seed", "4")
    one = eval_in_fresh_process(ckpt, tmp_path / "one.jsonl", 1, *args)
    two = eval_in_fresh_process(ckpt, tmp_path / "two.jsonl", 2, *args)
    first, second = read_jsonl(tmp_path / "one.jsonl"), read_jsonl(tmp_path / "two.jsonl")
    assert len(first) == 6 and first == second and one["spl"] == two["spl"]
    # Sampled actions, not a constant policy: the six episodes are not all the same walk.
    assert len({json.dumps(r["trajectory"]) for r in first}) > 1
    # In this process, after another evaluation (another split, other seeds): the same again,
    # and the global torch generator that training samples from is neither read nor moved.
    config, policy, _ = load_policy(ckpt)
    torch.manual_seed(123)
    before = torch.get_rng_state()
    evaluate(policy, config, "test", num_episodes=3, seed=9)
    _, records = evaluate(policy, config, "val", num_episodes=6, seed=4, checkpoint_update=3)
    assert torch.equal(torch.get_rng_state(), before)
    assert [r.to_dict() for r in records] == first
    # Another seed samples other actions.
    _, other = evaluate(policy, config, "val", num_episodes=6, seed=5)
    assert [r.trajectory for r in other] != [r["trajectory"] for r in first]


def test_draws_report_their_mean_and_each_draw(smoke_checkpoint, tmp_path):
    ckpt = smoke_checkpoint / "checkpoints" / "best.pt"
    summary = eval_in_fresh_process(
        ckpt, tmp_path / "r.jsonl", 2, "--split", "test", "--draws", "3", "--episodes", "4"
    )
    records = read_jsonl(tmp_path / "r.jsonl")
    assert [r["draw"] for r in records] == [0] * 4 + [1] * 4 + [2] * 4
    assert {r["split"] for r in records} == {"test"} and summary["seeds"] == [0, 1, 2]
    assert summary["episodes"] == 4 and summary["draws"] == 3 and len(summary["per_draw"]) == 3
    for key, attr in (("softspl", "softspl"), ("sr", "success")):
        draws = [np.mean([r[attr] for r in records if r["draw"] == d]) for d in range(3)]
        assert [d[key] for d in summary["per_draw"]] == pytest.approx(draws)
        assert summary[key] == pytest.approx(np.mean(draws))
    # The interval is Student-t over the episodes' means over draws.
    from scipy import stats

    per_episode = [np.mean([r["softspl"] for r in records if r["episode_id"] == e]) for e in
                   dict.fromkeys(r["episode_id"] for r in records)]  # fmt: skip
    sem = stats.sem(per_episode)
    half = stats.t.ppf(0.975, 3) * sem if sem > 0 else 0.0
    assert summary["softspl_ci95"] == pytest.approx(half)
    # Draw 0 of seed 1 is draw 1 of seed 0.
    eval_in_fresh_process(ckpt, tmp_path / "s1.jsonl", 2, "--split", "test", "--episodes", "4",
                          "--seed", "1")  # fmt: skip
    shifted = read_jsonl(tmp_path / "s1.jsonl")
    assert [r["trajectory"] for r in shifted] == [r["trajectory"] for r in records[4:8]]


def test_an_interrupted_evaluation_goes_on_after_its_last_whole_draw(
    smoke_checkpoint, tmp_path, monkeypatch
):
    """A final evaluation stopped in its third draw, then run again: the kept draws are not
    played again, and the records equal those of an evaluation never stopped. A kept draw of
    other weights or another evaluation is not used."""
    from trainer import evaluate as evaluate_module
    from trainer.kept_draws import KeptDraws, weights_digest
    from trainer.sim import Stopped

    config, policy, _ = load_policy(smoke_checkpoint / "checkpoints" / "best.pt")
    args = dict(num_episodes=4, draws=3, blank="visual", blank_mode="shuffle")
    _, whole = evaluate(policy, config, "test", **args)
    key = {"weights": weights_digest(policy), "split": "test", "blank": "visual"}
    played = []
    play = evaluate_module.play_episodes

    def counted(env, actor, n, seed=0, **kw):
        played.append(seed)
        return play(env, actor, n, seed=seed, **kw)

    monkeypatch.setattr(evaluate_module, "play_episodes", counted)
    done = [0]

    def progress(n):
        done[0] += n

    with pytest.raises(Stopped):  # stopped after 2 of its 3 draws and one more episode
        evaluate(policy, config, "test", **args, progress=progress,
                 should_stop=lambda: done[0] > 8, kept=KeptDraws(tmp_path, key))  # fmt: skip
    assert played == [0, 1, 2] and len(list(tmp_path.glob("*.json.gz"))) == 2
    played.clear()
    told: list[int] = []  # the ETA's count of kept episodes (trainer/time_left.py)
    summary, again = evaluate(
        policy, config, "test", **args, kept=KeptDraws(tmp_path, key), on_kept=told.append
    )
    assert played == [2] and told == [4, 4]  # draws 0 and 1 were kept, told apart
    assert [r.to_dict() for r in again] == [r.to_dict() for r in whole]
    assert summary == evaluate_module.summarize(whole)
    played.clear()
    evaluate(policy, config, "test", **args, kept=KeptDraws(tmp_path, {**key, "weights": "x"}))
    assert played == [0, 1, 2]  # other weights: nothing kept is theirs


def without_timing(lines: list[dict]) -> list[dict]:
    """Everything but the wall-clock figures (perf/fps, perf/eval_seconds, system/*)."""
    return [{k: v for k, v in line.items() if not k.startswith(WALL_CLOCK)} for line in lines]


class StopAfter:
    """``should_stop`` that says yes from its n-th question on (counts every call); with
    ``armed=False`` it counts only once ``arm()`` was called."""

    def __init__(self, n: int, armed: bool = True):
        self.n, self.calls, self.armed = n, 0, armed

    def arm(self) -> None:
        self.armed = True

    def __call__(self) -> bool:
        self.calls += self.armed
        return self.calls >= self.n


RESUMED_CONFIG = dict(num_updates=4, checkpoint_interval=1, eval_interval=2)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The run each interrupted one is compared with, trained once for all of them."""
    whole = tmp_path_factory.mktemp("whole")
    sink = JsonlSink(whole)
    train(preset_config("smoke", **RESUMED_CONFIG), whole, sink)
    sink.close()
    return whole


@pytest.mark.parametrize(
    "where", ["mid-rollout", "during-val-eval", "during-test-eval"], ids=lambda w: w
)
def test_resumed_run_equals_the_uninterrupted_one(tmp_path, monkeypatch, where, uninterrupted):
    """Bit-identical, not just close: the same operations on the same numbers in the same
    order (the resumed process restores weights, optimiser, episodes, recurrent state and
    generators exactly); only the wall-clock perf/fps differs."""
    import trainer.train as training

    config = preset_config("smoke", **RESUMED_CONFIG)
    whole = uninterrupted

    # smoke: 2 envs x 8 steps; should_stop is asked every step and after every update.
    stop = {
        "mid-rollout": StopAfter(12),  # the 3rd step of update 2
        "during-val-eval": StopAfter(25),  # the val evaluation after update 2
        "during-test-eval": StopAfter(5, armed=False),
    }[where]
    final_evaluation = training.final_evaluation

    def armed_final_evaluation(*args, **kwargs):
        stop.arm()
        return final_evaluation(*args, **kwargs)

    monkeypatch.setattr(training, "final_evaluation", armed_final_evaluation)
    cut = tmp_path / "cut"
    sink = JsonlSink(cut)
    result = train(config, cut, sink, should_stop=stop)
    sink.close()
    assert result.status == "stopped"
    saved = torch.load(result.checkpoint, weights_only=True)
    expected_stop = {"mid-rollout": (1, False), "during-val-eval": (2, True),
                     "during-test-eval": (4, True)}[where]  # fmt: skip
    assert (saved["update"], saved["pending_eval"]) == expected_stop
    sink = JsonlSink(cut)
    assert train(config, cut, sink, resume=True).status == "finished"
    sink.close()
    expected = without_timing(read_jsonl(whole / "metrics.jsonl"))
    assert without_timing(read_jsonl(cut / "metrics.jsonl")) == expected
    assert read_jsonl(cut / "episodes.jsonl") == read_jsonl(whole / "episodes.jsonl")
    assert any("test/spl" in line for line in expected)


def test_evaluation_interval_does_not_change_training(tmp_path):
    """In-training evaluations use their own generators: training is the same with or
    without them (up to the first difference, the val points themselves)."""
    lines = {}
    for interval in (0, 1):
        out = tmp_path / f"every-{interval}"
        sink = JsonlSink(out)
        config = preset_config("smoke", num_updates=3, eval_interval=interval, test_episodes=0)
        train(config, out, sink)
        sink.close()
        metrics = without_timing(read_jsonl(out / "metrics.jsonl"))
        lines[interval] = [line for line in metrics if "loss/value" in line]
    assert lines[0] == lines[1] and len(lines[0]) == 3


def test_final_result_is_the_best_val_checkpoint_on_test(tmp_path):
    config = preset_config("smoke", test_episodes=5, test_draws=2, probe="mean")
    sink = JsonlSink(tmp_path)
    train(config, tmp_path, sink)
    sink.close()
    best = torch.load(tmp_path / "checkpoints" / "best.pt", weights_only=True)
    test = [e for e in read_jsonl(tmp_path / "episodes.jsonl") if e["split"] == "test"]
    plain = [e for e in test if e["blank"] is None]
    assert len(plain) == 10 and sorted({e["draw"] for e in plain}) == [0, 1]
    assert {e["checkpoint_update"] for e in test} == {best["update"]}
    for blank in ("audio", "visual"):
        probe = [e for e in test if e["blank"] == blank]
        assert len(probe) == 10 and {e["blank_mode"] for e in probe} == {"mean"}
    final = [line for line in read_jsonl(tmp_path / "metrics.jsonl") if "test/spl" in line]
    assert len(final) == 1 and final[0]["test/checkpoint"] == best["update"]
    assert final[0]["test/softspl"] == pytest.approx(np.mean([e["softspl"] for e in plain]))
    probed = [line for line in read_jsonl(tmp_path / "metrics.jsonl") if "probe/audio/spl" in line]
    assert len(probed) == 1


def test_blank_modes_replace_only_the_blanked_modality():
    bank = {"spectrogram": torch.arange(4.0).view(4, 1, 1, 1).expand(4, 2, 3, 2).contiguous()}
    ids = ["a", "b", "c", "d"]
    depth = torch.rand(2, 4, 4, 1)
    spectrogram = torch.full((2, 2, 3, 2), 9.0)
    gens = [torch.Generator().manual_seed(i) for i in range(2)]

    def blanked(mode: str, episodes: list[str]) -> dict:
        tensors = {"depth": depth.clone(), "spectrogram": spectrogram.clone()}
        Blanker("audio", mode, bank, ids, "cpu")(tensors, episodes, gens)
        assert torch.equal(tensors["depth"], depth)  # vision untouched
        return tensors

    assert torch.equal(blanked("zero", ["a", "b"])["spectrogram"], torch.zeros(2, 2, 3, 2))
    assert torch.equal(blanked("mean", ["a", "b"])["spectrogram"], torch.full((2, 2, 3, 2), 1.5))
    # Shuffle: another episode's observation, never the episode's own, all others in turn.
    seen = set()
    for _ in range(200):
        out = blanked("shuffle", ["b", "d"])["spectrogram"]
        first, second = int(out[0, 0, 0, 0]), int(out[1, 0, 0, 0])
        assert first != 1 and second != 3
        seen.add(first)
    assert seen == {0, 2, 3}


def test_probe_modes_are_stored_apart_and_differ(smoke_checkpoint):
    config, policy, _ = load_policy(smoke_checkpoint / "checkpoints" / "best.pt")
    runs = {}
    for mode in ("shuffle", "mean", "zero"):
        _, records = evaluate(policy, config, "val", num_episodes=4, blank="audio", blank_mode=mode)
        assert {(r.blank, r.blank_mode) for r in records} == {("audio", mode)}
        runs[mode] = [r.trajectory for r in records]
    assert runs["shuffle"] != runs["zero"] or runs["mean"] != runs["zero"]
    with pytest.raises(ValueError, match="blank_mode='none' is not one of"):
        evaluate(policy, config, "val", num_episodes=1, blank="audio", blank_mode="none")


@pytest.mark.parametrize("mode", ["shuffle", "mean", "zero"])
def test_audio_probe_skips_the_spectrograms_and_plays_the_same(smoke_checkpoint, monkeypatch, mode):
    """The audio probe's env computes no spectrogram (the blanker replaces them all); its
    episodes are those of an env that computes them, record for record."""
    import trainer.evaluate as evaluation

    config, policy, _ = load_policy(smoke_checkpoint / "checkpoints" / "best.pt")
    made, make = [], evaluation._env

    def spy(config, split, sounds, num_envs, audio=None):
        env = make(config, split, sounds, num_envs, audio)
        made.append(env.core.audio)
        return env

    monkeypatch.setattr(evaluation, "_env", spy)
    args = dict(num_episodes=6, num_envs=3, blank="audio", blank_mode=mode, draws=2)
    _, skipped = evaluate(policy, config, "val", **args)
    assert made[-1] is False  # the playing env (the bank's, for shuffle/mean, hears)
    monkeypatch.setattr(evaluation, "_env", lambda c, sp, so, n, audio=None: make(c, sp, so, n))
    _, heard = evaluate(policy, config, "val", **args)
    assert [r.to_dict() for r in skipped] == [r.to_dict() for r in heard]
    assert len({r.spl for r in heard}) > 1 or len({len(r.trajectory) for r in heard}) > 1


class RowByRow:
    """A policy whose rows cannot depend on the batch: each row is its own forward. (Whether
    the network's kernels give the same rows at any batch is the CPU's property, checked where
    the study runs by benchmarks/bench_eval_envs.py.)"""

    def __init__(self, policy):
        self.policy = policy

    def eval(self):
        self.policy.eval()

    def act(self, obs, hidden, masks, deterministic, uniforms):
        rows = [
            self.policy.act(
                {k: v[i : i + 1] for k, v in obs.items()},
                hidden[i : i + 1],
                masks[i : i + 1],
                deterministic,
                None if uniforms is None else uniforms[i : i + 1],
            )
            for i in range(hidden.shape[0])
        ]
        return tuple(torch.cat(parts) for parts in zip(*rows, strict=True))


@pytest.mark.parametrize("blank", [None, "audio"])
def test_records_do_not_depend_on_how_many_episodes_play_side_by_side(smoke_checkpoint, blank):
    """Episode e of draw k is the same walk whether 2 or 5 envs play the evaluation: its
    start, sound, action samples and probe draws are its own, whichever row plays it."""
    config, policy, _ = load_policy(smoke_checkpoint / "checkpoints" / "best.pt")
    args = dict(num_episodes=7, blank=blank, draws=2, deterministic=False, seed=3)
    played = {}
    for envs in (2, 5):
        _, records = evaluate(RowByRow(policy), config, "val", num_envs=envs, **args)
        played[envs] = [r.to_dict() for r in records]
    assert len(played[2]) == 14 and played[2] == played[5]
    assert len({json.dumps(r["trajectory"]) for r in played[2]}) > 1  # not one walk for all


def test_eval_cli_rejects_bad_draws(smoke_checkpoint):
    r = subprocess.run(
        [sys.executable, "-m", "trainer", "eval", "--checkpoint",
         str(smoke_checkpoint / "checkpoints" / "best.pt"), "--draws", "0"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2 and "--draws 0: must be at least 1" in r.stderr


def test_shuffle_draws_one_other_episode_for_depth_and_rgb_alike():
    bank = {
        "depth": torch.arange(3.0).view(3, 1, 1, 1).expand(3, 2, 2, 1).contiguous(),
        "rgb": (10 * torch.arange(3))
        .to(torch.uint8)
        .view(3, 1, 1, 1)
        .expand(3, 2, 2, 3)
        .contiguous(),
    }
    blanker = Blanker("visual", "shuffle", bank, ["a", "b", "c"], "cpu")
    gens = [torch.Generator().manual_seed(i) for i in range(4)]
    for _ in range(50):
        tensors = {
            "depth": torch.zeros(4, 2, 2, 1),
            "rgb": torch.zeros(4, 2, 2, 3, dtype=torch.uint8),
        }
        blanker(tensors, ["a", "b", "c", "a"], gens)
        rows = tensors["depth"][:, 0, 0, 0].long()
        assert torch.equal(tensors["rgb"][:, 0, 0, 0].long(), 10 * rows)  # the same episode
        assert rows[0] != 0 and rows[1] != 1 and rows[2] != 2 and rows[3] != 0


def test_shuffle_needs_two_episodes(smoke_checkpoint):
    config, policy, _ = load_policy(smoke_checkpoint / "checkpoints" / "best.pt")
    with pytest.raises(ValueError, match="at least 2"):
        evaluate(policy, config, "val", num_episodes=1, blank="audio", blank_mode="shuffle")
    from trainer.config import ConfigError

    with pytest.raises(ConfigError, match="test_episodes >= 2"):
        preset_config("smoke", probe="shuffle", test_episodes=1)


def test_runs_never_resume_across_simulator_versions(smoke_checkpoint, tmp_path):
    import shutil

    from trainer.checkpoint import list_checkpoints, save_checkpoint
    from trainer.config import ConfigError

    run = tmp_path / "old"
    shutil.copytree(smoke_checkpoint, run)
    _, last = list_checkpoints(run)[-1]
    ckpt = torch.load(last, weights_only=True)
    del ckpt["config"]["sim_version"]  # made before versions were recorded: version 1
    save_checkpoint(last, **{k: v for k, v in ckpt.items() if k != "format"})
    with pytest.raises(ConfigError, match="simulator version 1, this code runs version 2"):
        train(preset_config("smoke"), run, JsonlSink(run), resume=True)
    with pytest.raises(ConfigError, match="made for simulator version 1"):
        train(preset_config("smoke", sim_version=1), tmp_path / "new", JsonlSink(tmp_path / "n"))


def test_a_stop_asked_after_the_last_update_still_finishes(tmp_path):
    """Asked to stop once the last update and its evaluations are done: the run is finished
    (it used to report itself stopped, with its test result already logged)."""
    config = preset_config("smoke")
    last = {"done": False}

    def on_update(update: int, values: dict) -> None:
        last["done"] = update == config.num_updates

    result = train(
        config, tmp_path, JsonlSink(tmp_path), should_stop=lambda: last["done"], on_update=on_update
    )
    assert last["done"] and result.status == "finished"


def test_best_pt_is_repaired_to_agree_with_the_resume_checkpoint(smoke_checkpoint, tmp_path):
    import shutil

    from trainer.checkpoint import checkpoint_path, save_checkpoint
    from trainer.train import repair_best

    run = tmp_path / "run"
    shutil.copytree(smoke_checkpoint, run)
    ckpt = torch.load(checkpoint_path(run, 2), weights_only=True)
    best = run / "checkpoints" / "best.pt"
    assert torch.load(best, weights_only=True)["update"] == 3  # written after update 3
    repair_best(run, ckpt, preset_config("smoke"))  # resuming from 2: best.pt is from later
    assert not best.exists()
    save_checkpoint(checkpoint_path(run, 2), **{**{k: v for k, v in ckpt.items() if k != "format"},
                                                "best_update": 2})  # fmt: skip
    repair_best(run, torch.load(checkpoint_path(run, 2), weights_only=True), preset_config("smoke"))
    assert torch.load(best, weights_only=True)["update"] == 2  # rewritten from the checkpoint
