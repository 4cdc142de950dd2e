"""The training run: PPO on the batched AudioGoal env, with checkpoints, evaluation and tracking.

``train(config, out_dir, tracker)`` is what ``avnav train`` and the backend's worker both call.
Updates are numbered from 1; everything logged for update u is logged after update u, and the
checkpoint of update u holds the state after it, so resuming from it continues at u + 1 and
asks the tracker to forget anything logged after u.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .checkpoint import (
    build_policy,
    checkpoint_path,
    checksum_path,
    list_checkpoints,
    load_checkpoint,
    load_policy,
    newest_good_checkpoint,
    save_checkpoint,
)
from .config import ConfigError, RunConfig, make_config, sim_version_of
from .evaluate import episode_record, episodes_played, evaluate
from .files import RunFault, write_atomic
from .hardware import resolve_precision
from .kept_draws import KeptDraws, weights_digest
from .models.policy import HIDDEN_SIZE
from .ppo import NonFinite, RolloutStorage, bf16_autocast, make_optimizer, ppo_update
from .sim import (
    SIM_VERSION,
    AudioGoalVectorEnv,
    Stopped,
    resolve_dataset,
    spectrum_store,
    use_audio_device,
)
from .system_metrics import SimWait, SystemSampler, machine_record, start_sampler
from .time_left import TimeLeft, val_check_due
from .tracking import Tracker

TRAIN_MAPS_PER_LOG = 4  # finished training episodes recorded each train_episode_log_interval
# Fault injection, for tests only (docs/TRAINING.md, "Diverging runs"): the rewards of this
# update's rollout are made NaN, so its PPO loss is NaN and the run must stop as diverged.
FAULT_NAN_AT_UPDATE = "AVNAV_FAULT_NAN_AT_UPDATE"


class Diverged(RunFault):
    """A NaN or infinite loss, value or gradient: the run cannot go on as it is. The message
    names what and the update; the checkpoint before it is kept (the bad update wrote none)."""


@dataclass
class RunResult:
    status: str  # "finished" or "stopped"
    update: int  # last completed update
    env_steps: int
    best_val_spl: float | None
    checkpoint: Path | None


AUDIO_ENV = "AVNAV_SIM_AUDIO_DEVICE"


def audio_on_gpu() -> bool:
    """$AVNAV_SIM_AUDIO_DEVICE: ``auto`` (default: a run on CUDA computes the sound's part of
    first visits there) or ``cpu`` (on the CPU with numpy, as a CPU run does: to compare)."""
    value = os.environ.get(AUDIO_ENV, "auto")
    if value not in ("auto", "cpu"):
        raise ConfigError(f"${AUDIO_ENV}={value!r} must be auto or cpu")
    return value == "auto"


def pick_device(config: RunConfig) -> torch.device:
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' was asked for but no CUDA device is available")
    if config.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(config.device)


def _plain(value):
    """Numpy scalars and arrays as Python numbers and lists (checkpoints load weights_only)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


class _EpisodeStats:
    """Running means over the last ``window`` finished training episodes."""

    def __init__(self, num_envs: int, window: int):
        self.returns = np.zeros(num_envs)
        self.window = {
            k: deque(maxlen=window) for k in ("return", "success", "spl", "sna", "softspl")
        }
        self.finished = 0
        self.recent: deque = deque(maxlen=TRAIN_MAPS_PER_LOG)
        # Lengths of recent episodes, for the ETA's first guess at an evaluation's time (not
        # logged, not checkpointed: a resumed run refills it).
        self.steps: deque = deque(maxlen=window)

    def add(self, rewards: np.ndarray, done: np.ndarray, infos: dict) -> None:
        self.returns += rewards
        for i in np.flatnonzero(done):
            final = {k: v[i] for k, v in infos["final_info"].items() if not k.startswith("_")}
            self.window["return"].append(self.returns[i])
            for k in ("success", "spl", "sna", "softspl"):
                self.window[k].append(float(final[k]))
            self.recent.append(final)
            self.steps.append(int(final["num_steps"]))
            self.returns[i] = 0.0
            self.finished += 1

    def state(self) -> dict:
        """Everything, including the returns of episodes still running: a resume continues
        the running means and the episode maps exactly."""
        window = {k: [float(x) for x in v] for k, v in self.window.items()}
        return {
            "window": window,
            "finished": int(self.finished),
            "returns": self.returns.tolist(),
            "recent": [_plain(r) for r in self.recent],
        }

    def restore(self, state: dict) -> None:
        for k, values in state["window"].items():
            self.window[k].extend(values)
        self.finished = state["finished"]
        if "returns" in state:  # checkpoints before exact resume hold only the window
            self.returns[:] = state["returns"]
            self.recent.extend(state["recent"])

    def mean_steps(self) -> float | None:
        return float(np.mean(self.steps)) if self.steps else None

    def scalars(self) -> dict[str, float]:
        out = {f"train/{k}": float(np.mean(v)) for k, v in self.window.items() if v}
        out["train/episodes"] = float(self.finished)
        return out


def _decayed(config: RunConfig, update: int) -> tuple[float, float]:
    """Linear decay to 0 over the run (habitat's linear lr and clip schedules)."""
    frac = 1.0 - (update - 1) / config.num_updates
    lr = config.lr * frac if config.linear_lr_decay else config.lr
    clip = config.clip * frac if config.linear_clip_decay else config.clip
    return lr, clip


def say_on_stderr(text: str) -> None:
    """A line of the run's log from the trainer itself (a worker's run log has stderr too)."""
    print(text, file=sys.stderr, flush=True)


def check_resumable(
    out_dir: str | Path, config: RunConfig, path: str | Path | None = None
) -> tuple[Path, dict]:
    """The checkpoint to resume from, loaded, if it holds the network ``config`` describes:
    ``path``, or the run folder's newest that loads (the damaged ones after it are said on
    stderr and skipped; the resume drops what was logged after the one it takes)."""
    if path is None:
        found = newest_good_checkpoint(out_dir, None, say_on_stderr)
        if found is None:
            folder = Path(out_dir) / "checkpoints"
            if list_checkpoints(out_dir):
                raise FileNotFoundError(
                    f"--resume {out_dir}: none of the checkpoints in {folder} loads (see above)"
                )
            raise FileNotFoundError(f"--resume {out_dir}: no checkpoints in {folder}")
        path, ckpt = found
    else:
        path, ckpt = Path(path), load_checkpoint(path)
    trained_on = sim_version_of(ckpt["config"])
    if trained_on != SIM_VERSION:
        raise ConfigError(
            f"--resume {out_dir}: its checkpoints were trained on simulator version "
            f"{trained_on}, this code runs version {SIM_VERSION} (the unheard split, RIRs or "
            "caches changed): results would mix both; start a new run"
        )
    saved = make_config(ckpt["config"]).model_signature()
    wanted = config.model_signature()
    if saved != wanted:
        diff = ", ".join(
            f"{k}: {saved[k]!r} saved, {wanted[k]!r} asked" for k in saved if saved[k] != wanted[k]
        )
        raise ConfigError(f"--resume {out_dir}: its checkpoints hold a different network ({diff})")
    return path, ckpt


def _snapshot(env, storage: RolloutStorage, generator: torch.Generator, stats, env_steps):
    """The state between two updates that, with the weights and the optimiser, continues a run
    exactly: the envs' episodes and generators, the recurrent state, the running stats."""
    return {
        "env_state": env.state(),
        "hidden": storage.hidden[0].clone(),
        "masks": storage.masks[0].clone(),
        "rng": {"torch": generator.get_state(), "env": env.np_random.bit_generator.state},
        "episode_stats": stats.state(),
        "env_steps": env_steps,
    }


def train(
    config: RunConfig,
    out_dir: str | Path,
    tracker: Tracker,
    resume: bool | str | Path = False,
    should_stop: Callable[[], bool] = lambda: False,
    on_update: Callable[[int, dict], None] | None = None,
) -> RunResult:
    """Run (or resume) ``config`` in ``out_dir`` (``_train``), with its system metrics sampled
    on a thread (system_metrics.py) for as long as it trains."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # Where it ran, beside config.json (the worker also records it in the run's row).
    write_atomic(out_dir / "machine.json", json.dumps(machine_record(), indent=2), out_dir)
    device = pick_device(config)
    # On a GPU the sound's part of the simulator's first visits (convolution, STFT) runs
    # there too, batched; the RIRs stay on the CPU's threads or worker processes.
    audio = str(device) if audio_on_gpu() and device.type == "cuda" else None
    cuda = config.sim_version == SIM_VERSION and device.type == "cuda"
    sampler = start_sampler(out_dir, spectrum_store.root(), cuda)
    try:
        use_audio_device(audio)
        return _train(config, out_dir, tracker, resume, should_stop, on_update, sampler)
    finally:
        use_audio_device(None)
        if sampler is not None:
            sampler.stop()


def _train(
    config: RunConfig,
    out_dir: Path,
    tracker: Tracker,
    resume: bool | str | Path,
    should_stop: Callable[[], bool],
    on_update: Callable[[int, dict], None] | None,
    sampler: SystemSampler | None,
) -> RunResult:
    """Run (or resume) ``config`` in ``out_dir``; returns when finished or asked to stop.

    ``resume``: True for the run folder's newest checkpoint that loads, or the path of the one
    to use.
    Whatever the tracker holds beyond the starting point is dropped first (a fresh start drops
    everything), so a restarted run never duplicates points. A resumed run replays the
    uninterrupted one: the checkpoint holds the envs' episodes, the recurrent state and the
    run's own generator (action sampling, mini-batches), and evaluation never touches them.
    """
    if config.sim_version != SIM_VERSION:
        raise ConfigError(
            f"sim_version: this run was made for simulator version {config.sim_version}, this "
            f"code runs version {SIM_VERSION}; submit it again to train on this one"
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # What the run is doing, for the dashboard: a run sits at its update for minutes while
    # scenes are built or a val check or the test runs.
    tracker.set_status("running", phase="building scenes, episodes and the networks")
    device = pick_device(config)
    ckpt = None
    if resume:
        _, ckpt = check_resumable(out_dir, config, None if resume is True else resume)
    config = effective_config(config, ckpt)
    bf16 = config.precision == "bf16"
    if config.torch_threads:
        torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)  # the initial weights
    generator = torch.Generator().manual_seed(config.seed)  # everything training samples

    env = AudioGoalVectorEnv(
        num_envs=config.num_envs,
        dataset=config.dataset,
        split="train",
        sounds=config.sounds,
        visual=config.visual,
        audio=config.audio,
        max_episode_steps=config.max_episode_steps,
        copy=False,
    )
    policy = build_policy(config).to(device)
    optimizer = make_optimizer(policy, config.lr, config.adam_eps)
    shapes = {k: s.shape for k, s in env.single_observation_space.spaces.items()}
    dtypes = {
        k: torch.uint8 if s.dtype == np.uint8 else torch.float32
        for k, s in env.single_observation_space.spaces.items()
    }
    storage = RolloutStorage(
        config.rollout_steps, config.num_envs, shapes, dtypes, HIDDEN_SIZE, device
    )
    stats = _EpisodeStats(config.num_envs, config.stats_window)
    start, env_steps, best_spl, best_update, pending_eval = 1, 0, None, None, False
    storage.masks[0].zero_()
    if not resume:
        obs, _ = env.reset(seed=config.seed)
    else:
        policy.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        start, env_steps, best_spl = ckpt["update"] + 1, ckpt["env_steps"], ckpt.get("best_val_spl")
        pending_eval = bool(ckpt.get("pending_eval"))
        best_update = ckpt.get("best_update")
        repair_best(out_dir, ckpt, config)
        if "env_state" in ckpt:
            obs, _ = env.load_state(ckpt["env_state"])
            storage.hidden[0].copy_(ckpt["hidden"])
            storage.masks[0].copy_(ckpt["masks"])
            generator.set_state(ckpt["rng"]["torch"])
        else:  # a checkpoint from before exact resume: fresh episodes from its generators
            obs, _ = env.reset(seed=config.seed + ckpt["update"])
            env.np_random.bit_generator.state = ckpt["rng"]["env"]
            generator.set_state(ckpt["rng"]["torch"])
        if "episode_stats" in ckpt:
            stats.restore(ckpt["episode_stats"])
    for k, v in obs.items():
        storage.obs[k][0].copy_(torch.from_numpy(v))
    tracker.resume_from(start - 1)
    clock = time_left(config)
    clock.at(start - 1, check_pending=pending_eval)
    tracker.set_status(
        "running",
        update=start - 1,
        env_steps=env_steps,
        progress=(start - 1) / config.num_updates,
        phase="training",
        eta_seconds=clock.seconds(),
    )
    last_checkpoint: Path | None = None
    between = _snapshot(env, storage, generator, stats, env_steps)  # as of the last update

    def set_phase(phase: str, **count: int) -> None:
        tracker.set_status("running", phase=phase, eta_seconds=clock.seconds(), **count)

    def checkpoint(update: int, pending: bool = False) -> Path:
        nonlocal last_checkpoint
        path = checkpoint_path(out_dir, update)
        save_checkpoint(
            path,
            config=config.model_dump(),
            model=policy.state_dict(),
            optimizer=optimizer.state_dict(),
            update=update,
            best_val_spl=best_spl,
            best_update=best_update,
            pending_eval=pending,
            **between,
        )
        for _, old in list_checkpoints(out_dir)[: -config.keep_checkpoints]:
            old.unlink(missing_ok=True)
            checksum_path(old).unlink(missing_ok=True)
        last_checkpoint = path
        return path

    def evaluate_now(update: int) -> dict[str, float] | None:
        """Val (and, after the last update, test) evaluation of update ``update``, then its
        checkpoint; None if asked to stop first (the checkpoint then says the evaluation is
        still to do, and a resume does it before training on)."""
        nonlocal best_spl, best_update
        began = time.perf_counter()
        what = f"val check of update {update}"
        set_phase(what)
        try:
            summary, records = evaluate(
                policy,
                config,
                "val",
                num_episodes=config.eval_episodes,
                device=device,
                record_frames=2,
                progress=EpisodeCount(what, clock.val_episodes, set_phase, clock, "val"),
                should_stop=should_stop,
                checkpoint_update=update,
            )
            values = {f"val/{k}": summary[k] for k in ("spl", "sr", "sna", "softspl")}
            seconds = time.perf_counter() - began  # the val check alone, not the test
            improved = best_spl is None or summary["spl"] > best_spl
            if improved:
                # The best checkpoint is for evaluation: the network without the optimiser.
                save_checkpoint(
                    out_dir / "checkpoints" / "best.pt",
                    config=config.model_dump(),
                    model=policy.state_dict(),
                    update=update,
                    env_steps=env_steps,
                    val=values,
                    val_episodes=summary["episodes"],
                )
            final = []
            if update == config.num_updates and config.test_episodes:
                final = final_evaluation(config, out_dir, device, should_stop, set_phase, clock)
        except Stopped:
            policy.train()
            path = checkpoint(update, pending=True)
            tracker.log_checkpoint(update, env_steps, str(path), {})
            return None
        policy.train()
        if improved:  # recorded only once the update's evaluations all ran
            best_spl, best_update = summary["spl"], update
        tracker.log_scalars(update, env_steps, {**values, "perf/eval_seconds": seconds})
        tracker.log_episodes(update, env_steps, "eval", records)
        for scalars, test_records in final:
            values.update(scalars)
            tracker.log_scalars(update, env_steps, scalars)
            tracker.log_episodes(update, env_steps, "eval", test_records)
        path = checkpoint(update)
        tracker.log_checkpoint(update, env_steps, str(path), values)
        return values

    def diverged(what: NonFinite, update: int) -> Diverged:
        kept = list_checkpoints(out_dir)
        where = (
            f"its last good checkpoint, update {kept[-1][0]}, is kept: resume from it"
            if kept
            else "it has no checkpoint yet: a resume starts it over"
        )
        return Diverged(
            f"{what} at update {update}; the run stopped before the update changed its "
            f"weights, and {where} (e.g. with a smaller lr: avnav resume ID --set lr=...)"
        )

    nan_at = int(os.environ.get(FAULT_NAN_AT_UPDATE) or 0)
    sim_wait = SimWait()
    update = start - 1
    if pending_eval and evaluate_now(update) is None:
        return RunResult("stopped", update, env_steps, best_spl, last_checkpoint)
    for update in range(start, config.num_updates + 1):
        t0 = time.perf_counter()
        lr, clip = _decayed(config, update)
        for group in optimizer.param_groups:
            group["lr"] = lr
        policy.eval()
        stopped = False
        sim_seconds = 0.0
        for t in range(config.rollout_steps):
            with torch.inference_mode(), bf16_autocast(policy, bf16):
                step_obs = {k: v[t] for k, v in storage.obs.items()}
                uniforms = torch.rand(config.num_envs, generator=generator).to(device)
                value, action, log_prob, hidden = policy.act(
                    step_obs, storage.hidden[t], storage.masks[t], uniforms=uniforms
                )
            actions = action.cpu().numpy()
            t_sim = time.perf_counter()
            obs, rewards, terminated, truncated, infos = env.step(actions)
            sim_seconds += time.perf_counter() - t_sim
            done = terminated | truncated
            stats.add(rewards, done, infos)
            storage.insert(
                {k: torch.from_numpy(v) for k, v in obs.items()},
                hidden,
                action,
                log_prob,
                value,
                torch.as_tensor(rewards, dtype=torch.float32).view(-1, 1),
                torch.as_tensor(~done, dtype=torch.float32).view(-1, 1),
            )
            if should_stop():
                stopped = True
                break
        if stopped:
            update -= 1
            break
        t_rollout = time.perf_counter()
        if update == nan_at:
            storage.rewards.fill_(float("nan"))
        with torch.inference_mode(), bf16_autocast(policy, bf16):
            next_value = policy.value(
                {k: v[-1] for k, v in storage.obs.items()}, storage.hidden[-1], storage.masks[-1]
            )
        storage.compute_returns(next_value, config.gamma, config.gae_lambda)
        policy.train()
        try:
            losses = ppo_update(
                policy,
                optimizer,
                storage,
                clip,
                config.ppo_epochs,
                config.num_mini_batch,
                config.value_loss_coef,
                config.entropy_coef,
                config.max_grad_norm,
                bf16,
                config.clip_value_loss,
                generator,
            )
        except NonFinite as exc:  # nothing of this update is logged or checkpointed
            raise diverged(exc, update) from None
        storage.after_update()
        env_steps += config.rollout_steps * config.num_envs
        t_end = time.perf_counter()
        clock.trained(update, t_end - t0, stats.mean_steps())
        values = {
            **stats.scalars(),
            **losses,
            **{f"fusion/{k}": v for k, v in policy.modality_weights().items()},
            "perf/fps": config.rollout_steps * config.num_envs / (t_end - t0),
            # Where an update's time goes: simulator steps + acting, then GAE + the PPO epochs.
            "perf/rollout_seconds": t_rollout - t0,
            "perf/update_seconds": t_end - t_rollout,
            "ppo/lr": lr,
            "ppo/clip": clip,
        }
        sim_wait.add(sim_seconds, t_end - t0)
        if sampler is not None and (sample := sampler.take()) is not None:
            # The newest sample goes with the update it ends (None: none since the last one).
            share = sim_wait.share()
            values.update(sample, **({} if share is None else {"system/sim_wait_share": share}))
        tracker.log_scalars(update, env_steps, values)
        if update % config.train_episode_log_interval == 0 and stats.recent:
            records = [episode_record(i, "train", config.sounds) for i in stats.recent]
            tracker.log_episodes(update, env_steps, "train", records)
            stats.recent.clear()
        between = _snapshot(env, storage, generator, stats, env_steps)
        last = update == config.num_updates
        if val_check_due(update, config.num_updates, config.eval_interval):
            evaluated = evaluate_now(update)
            if evaluated is None:
                return RunResult("stopped", update, env_steps, best_spl, last_checkpoint)
            values.update(evaluated)
        elif update % config.checkpoint_interval == 0:
            path = checkpoint(update)
            tracker.log_checkpoint(update, env_steps, str(path), {})
        tracker.set_status(
            "running",
            update=update,
            env_steps=env_steps,
            progress=update / config.num_updates,
            fps=values["perf/fps"],
            phase="finishing" if last else "training",
            eta_seconds=clock.seconds(),
        )
        if on_update is not None:
            on_update(update, values)
        if should_stop() and update < config.num_updates:  # the last update: it is finished
            break
    else:
        tracker.set_status("finished", update=update, env_steps=env_steps, progress=1.0)
        return RunResult("finished", update, env_steps, best_spl, last_checkpoint)
    # Stopped: keep the last completed update so a resume continues from exactly there (the
    # weights and optimiser have not changed since; ``between`` is the state after it).
    if update >= start and (
        last_checkpoint is None or not last_checkpoint.name.endswith(f"{update:06d}.pt")
    ):
        path = checkpoint(update)
        tracker.log_checkpoint(update, env_steps, str(path), {})
    return RunResult("stopped", update, env_steps, best_spl, last_checkpoint)


def effective_config(config: RunConfig, resume_from: dict | str | Path | None = None) -> RunConfig:
    """``config`` as it trains: "auto" precision resolved for its device, or to the precision
    of the checkpoint it resumes from (``resume_from``: loaded, or its path, read only when
    there is something to resolve), so checkpoints and the run's record name the arithmetic."""
    if config.precision != "auto":
        return config
    if isinstance(resume_from, str | Path):
        resume_from = load_checkpoint(resume_from)
    saved = make_config(resume_from["config"]).precision if resume_from is not None else None
    precision = resolve_precision(config.precision, pick_device(config), saved)
    return config.model_copy(update={"precision": precision})


def repair_best(out_dir: Path, ckpt: dict, config: RunConfig) -> None:
    """Make best.pt agree with the checkpoint a run resumes from. best.pt is written during an
    evaluation, before that update's checkpoint: a kill in between leaves a best.pt of an
    update the resume replays (dropped: the replay writes it again), or a checkpoint that says
    it is the best while best.pt is older (rewritten from the checkpoint's weights)."""
    path = out_dir / "checkpoints" / "best.pt"
    saved = _best_update(path)
    if saved is not None and saved > ckpt["update"]:
        path.unlink()
        checksum_path(path).unlink(missing_ok=True)
        saved = None
    best = ckpt.get("best_update")
    if best is None or saved == best:
        return
    # best.pt is missing or damaged: rewritten from the checkpoint of the best update, if one
    # on disk loads (the resumed one, or an older numbered one still kept).
    source = ckpt if best == ckpt["update"] else _loadable(checkpoint_path(out_dir, best))
    if source is None:
        if saved is None and path.exists():
            raise RunFault(
                f"{path} is damaged and no checkpoint of its update {best} is left to rebuild "
                "it from: the run's best val checkpoint is lost"
            )
        return  # no best.pt of that update was ever kept (runs without val checks)
    save_checkpoint(
        path,
        config=config.model_dump(),
        model=source["model"],
        update=best,
        env_steps=source["env_steps"],
        val={"val/spl": ckpt.get("best_val_spl")},
    )


def _best_update(path: Path) -> int | None:
    """The update best.pt holds; None if there is none or it is damaged (said on stderr)."""
    if not path.is_file():
        return None
    found = _loadable(path)
    return None if found is None else found["update"]


def _loadable(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        return load_checkpoint(path)
    except ValueError as exc:
        say_on_stderr(f"{exc}: skipped")
        return None


def _fixed(config: RunConfig, split: str, asked: int | None) -> int:
    """How many of a split's fixed episodes an evaluation asking for ``asked`` plays."""
    fixed = resolve_dataset(config.dataset).episodes(split, config.sounds)
    return episodes_played(len(fixed), asked)


def time_left(config: RunConfig, now: Callable[[], float] = time.monotonic) -> TimeLeft:
    """The ETA of a run of ``config``: its updates, val checks and final phases to time."""
    return TimeLeft(
        config.num_updates,
        config.eval_interval,
        _fixed(config, "val", config.eval_episodes),
        _final_episodes(config),
        config.rollout_steps * config.num_envs,
        now=now,
    )


def final_blanks(config: RunConfig) -> tuple[str | None, ...]:
    """The final evaluation's phases, by what each blanks: the test, then each modality probe
    (none without test episodes)."""
    if not config.test_episodes:
        return ()
    return (None, *(("audio", "visual") if config.probe != "none" else ()))


def _final_episodes(config: RunConfig) -> list[int]:
    """Episodes each phase of the final evaluation plays (all its draws)."""
    total = _fixed(config, "test", config.test_episodes) * config.test_draws
    return [total for _ in final_blanks(config)]


class EpisodeCount:
    """An evaluation's progress in its phase (``say(what, episodes_done=240,
    episodes_total=500)``), said about every ``SECONDS`` and at the end (each report is a
    database write). The count goes apart from the phase's name so that sinks need not parse it
    (tracking.phase_text writes both as one line). With ``clock``, the phase (``kind`` and
    ``index``: TimeLeft.begin) and every count go to the run's ETA."""

    SECONDS = 2.0

    def __init__(
        self,
        what: str,
        total: int,
        say: Callable[..., None],
        clock: TimeLeft | None = None,
        kind: str = "val",
        index: int = 0,
    ):
        self.what, self.total, self.say, self.clock = what, total, say, clock
        self.done, self.said = 0, time.monotonic()
        if clock is not None:
            clock.begin(kind, total, index)

    def kept(self, episodes: int) -> None:
        """Episodes of a kept draw: counted (by ``__call__``) but not played."""
        if self.clock is not None:
            self.clock.kept(episodes)

    def __call__(self, episodes: int) -> None:
        self.done += episodes
        if self.clock is not None:
            self.clock.played(self.done)
        if time.monotonic() - self.said >= self.SECONDS or self.done >= self.total:
            self.said = time.monotonic()
            self.say(self.what, episodes_done=self.done, episodes_total=self.total)


def _final_key(config: RunConfig, weights: str, update: int, blank: str | None) -> dict:
    """What a kept draw of the final evaluation must match (kept_draws.py)."""
    return {
        "weights": weights,
        "checkpoint_update": update,
        "split": "test",
        "sounds": config.sounds,
        "dataset": config.dataset,
        "episodes": config.test_episodes,
        "blank": blank,
        "blank_mode": config.probe if blank else None,
        "deterministic": config.eval_deterministic,
        "max_steps": config.eval_max_episode_steps,
        "sim_version": SIM_VERSION,
    }


def final_evaluation(
    config: RunConfig,
    out_dir: Path,
    device,
    should_stop: Callable[[], bool],
    on_phase: Callable[..., None] = lambda phase, **count: None,
    clock: TimeLeft | None = None,
) -> list[tuple[dict[str, float], list]]:
    """The run's result, as SoundSpaces reports it: the best val checkpoint on the test
    episodes (sampled actions, the task's step limit), ``test_draws`` draws averaged; with
    ``probe``, the same again with audio and with vision blanked. [(scalars, records)]."""
    _, policy, ckpt = load_policy(out_dir / "checkpoints" / "best.pt", config)
    weights = weights_digest(policy)
    policy.to(device)
    out = []
    phases = zip(final_blanks(config), _final_episodes(config), strict=True)
    for index, (blank, total) in enumerate(phases):
        what = "test" if blank is None else f"modality probe ({blank} blanked)"
        what = f"{what}: best val checkpoint (update {ckpt['update']})"
        on_phase(what)
        count = EpisodeCount(what, total, on_phase, clock, "final", index)
        summary, records = evaluate(
            policy,
            config,
            "test",
            num_episodes=config.test_episodes,
            blank=blank,
            blank_mode=config.probe if blank else "shuffle",
            draws=config.test_draws,
            device=device,
            progress=count,
            on_kept=count.kept,
            should_stop=should_stop,
            checkpoint_update=ckpt["update"],
            kept=KeptDraws(out_dir / "final", _final_key(config, weights, ckpt["update"], blank)),
        )
        prefix = "test" if blank is None else f"probe/{blank}"
        scalars = {f"{prefix}/{k}": summary[k] for k in ("spl", "sr", "sna", "softspl")}
        if blank is None:
            scalars["test/checkpoint"] = float(ckpt["update"])
        out.append((scalars, records))
    return out
