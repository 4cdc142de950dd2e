"""``avnav study plan``: the next study, sized from a pilot's measured spread and speed.

From the pilot runs of each arm (fusion): every run's score (as Table 1 and ``GET
/api/compare`` score it), the seeds' SD pooled over the arms, the seeds per arm that find a true
difference of ``effect`` points with 80 % power in Welch's test at alpha / claims (Holm's first,
strictest step: the plan holds for every claim of the family), and what that costs at the
frames per second the pilot runs trained at. Planning from a measured SD, not an assumed one,
is the practice of Henderson et al. (2018) and Colas et al. (2018): pilot, then power. The
plan ends with the one command that queues it: the pilot's settings, the study's arms and seeds.
"""

from __future__ import annotations

import json
import math
import shlex
import statistics

from sqlalchemy import select

from trainer import stats

from . import aggregate
from .models import MetricPoint, Run
from .store import Store

# The seconds a trainer reports for each update's parts and each val check (trainer/train.py).
TIMED_PARTS = ("perf/rollout_seconds", "perf/update_seconds", "perf/eval_seconds")
# What the study's command sets itself (its sweep, its seeds, its length), not the pilot's.
OWN_FIELDS = ("fusion", "seed", "num_updates")


def study_tag(pilot_tag: str) -> str:
    """The study's tag by default: the pilot's without ``-pilot`` (study:crfn-v2-pilot ->
    study:crfn-v2), or with ``-study`` added where it has none (study:q -> study:q-study)."""
    if pilot_tag.endswith("-pilot"):
        return pilot_tag.removesuffix("-pilot")
    return pilot_tag + "-study"


def submit_command(
    pilot: list[Run], arms: list[str], seeds: int, frames: int, tag: str, also: str | None = None
) -> tuple[str | None, str | None]:
    """The ``avnav submit`` line that queues the study: the pilot runs' preset and the fields
    they set beyond it (one setting for all of them, or no command: which field differs),
    ``fusion`` swept over ``arms``, ``seeds`` seeds, runs of at least ``frames`` frames, tagged
    ``tag`` (and ``also``, named after it, for a part of the study). (command, None) or
    (None, why not)."""
    from trainer.presets import PRESETS, preset_config

    if not pilot:
        return None, "no pilot run"
    first = {k: v for k, v in pilot[0].config.items() if k not in OWN_FIELDS}
    for run in pilot[1:]:
        config = {k: v for k, v in run.config.items() if k not in OWN_FIELDS}
        differs = sorted(k for k in first.keys() | config.keys() if first.get(k) != config.get(k))
        if differs:
            return None, f"the pilot runs differ in {differs[0]} beyond their fusion and seed"
    # One setting for all of them: any of their presets plus what they set beyond it.
    preset = next((r.preset for r in pilot if r.preset in PRESETS), None)
    if preset is None:
        return None, "the pilot runs name no preset to start from"
    base = preset_config(preset).model_dump()
    sets = {k: v for k, v in first.items() if base.get(k) != v}
    per_update = first["num_envs"] * first["rollout_steps"]
    updates = math.ceil(frames / per_update)
    words = ["avnav", "submit", "--preset", preset]
    for key, value in sorted(sets.items()):
        text = value if isinstance(value, str) and not _json_like(value) else json.dumps(value)
        words += ["--set", f"{key}={text}"]
    words += ["--set", f"num_updates={updates}", "--sweep", f"fusion={','.join(arms)}"]
    words += ["--seeds", str(seeds), "--tag", tag]
    words += ["--tag", also] if also else []
    words += ["--name", (also or tag).removeprefix("study:")]
    return shlex.join(words), None


def _json_like(text: str) -> bool:
    """A string --set would read as another type (a number, true, null): it goes quoted."""
    try:
        json.loads(text)
    except json.JSONDecodeError:
        return False
    return True


def _frames_per_second(store: Store, run: Run) -> float | None:
    """What the run trains at on its machine: its frames over the median seconds of each part
    it reported (an update's rollout and PPO epochs, a val check) times how often it did each.
    Medians, because a study's runs share machines with other work for minutes at a time, and
    are paused: the v2 pilot's first run, at update 470, had trained 481,280 frames in 17,871 s
    of its attempts (27 frames/s), ~100 frames/s by its medians. A run that reported none: its
    frames over the seconds its attempts trained, else its last rate."""
    with store.read() as s:
        rows = s.execute(
            select(MetricPoint.key, MetricPoint.value).where(
                MetricPoint.run_id == run.id, MetricPoint.key.in_(TIMED_PARTS)
            )
        ).all()
    parts: dict[str, list[float]] = {}
    for key, value in rows:
        parts.setdefault(key, []).append(value)
    seconds = sum(statistics.median(v) * len(v) for v in parts.values())
    updates = {"perf/rollout_seconds", "perf/update_seconds"} <= parts.keys()
    if updates and seconds > 0 and run.env_steps:  # a log of some parts only times nothing
        return run.env_steps / seconds
    if run.trained_seconds and run.env_steps:
        return run.env_steps / run.trained_seconds
    return run.fps or None


def plan(
    store: Store,
    runs: dict[str, list[Run]],
    effect: float,
    claims: int,
    frames: int | None = None,
    metric: str = "spl",
    split: str = "test",
    arms: list[str] | None = None,
    tag: str = "study:next",
    budget: float | None = None,
    part: tuple[str, str] | None = None,
) -> dict:
    """The plan as a dict (``markdown`` writes it): per arm its runs, scores and speed; the
    pooled seed SD; seeds per arm; frames per run (the pilot's, unless ``frames``); hours; the
    command that queues it, its runs tagged ``tag``. With a ``budget`` in hours: whether the
    study fits, and the largest part within it that answers one claim (``part``, A:B; default
    the first two arms): its seeds, the effect it finds, its power and its command."""
    if not effect > 0:
        raise ValueError(f"effect {effect:g}: give the true difference to find, in points (> 0)")
    if claims < 1:
        raise ValueError(f"claims {claims}: the family has at least one claim")
    # The study's arms may be more than the pilot's (controls not piloted): the spread and the
    # speed come from the pilot's arms, the cost counts the study's.
    arms = arms or sorted(runs)
    if not runs:
        raise ValueError("no finished pilot run with that tag and sounds")
    if budget is not None and not (budget > 0 and math.isfinite(budget)):
        raise ValueError(f"budget {budget:g}: give the hours the machine can train, > 0")
    if part is not None and (len(set(part)) != 2 or not set(part) <= set(arms)):
        raise ValueError(
            f"part {':'.join(part)}: name two different arms of the study A:B ({', '.join(arms)})"
        )
    key = aggregate.COMPARE_METRICS[metric]
    rows, groups, speeds, lengths = [], [], [], []
    for arm in dict.fromkeys([*sorted(runs), *arms]):
        scores, ids = [], []
        for run in runs.get(arm, []):
            result = aggregate.run_result(store, run, split)
            per_episode = (result or {}).get("_per_episode", {}).get(key)
            if not per_episode:
                continue  # not evaluated on the split: it says nothing of the spread
            scores.append(100 * statistics.fmean(per_episode.values()))
            ids.append(run.id)
            if (fps := _frames_per_second(store, run)) is not None:
                speeds.append(fps)
            lengths.append(run.num_updates * run.frames_per_update or run.env_steps)
        rows.append({"arm": arm, "runs": ids, "scores": scores, "in_study": arm in arms,
                     "mean": statistics.fmean(scores) if scores else None,
                     "sd": statistics.stdev(scores) if len(scores) >= 2 else None})  # fmt: skip
        groups.append(scores)
    if sum(len(g) >= 2 for g in groups) == 0:
        have = ", ".join(f"{row['arm']} {len(row['runs'])}" for row in rows if row["runs"])
        raise ValueError(
            f"no arm has 2 {split}-evaluated pilot runs ({have or 'none yet'}): the seeds' "
            "spread is unknown; plan once the pilot's runs have finished"
        )
    sd = stats.pooled_sd(groups)
    if sd == 0:
        raise ValueError("the pilot runs of each arm scored the same: no spread to plan from")
    alpha = stats.ALPHA / claims
    seeds = stats.seeds_needed(effect, sd, alpha=alpha)
    frames = frames or (max(lengths) if lengths else None)
    fps = statistics.median(speeds) if speeds else None
    hours = None
    if seeds is not None and frames and fps:
        hours = len(arms) * seeds * frames / fps / 3600  # the study's arms, piloted or not
    command = None
    no_command = "no seed count to queue" if seeds is None else "no frames per run to queue"
    pilot = sorted((r for group in runs.values() for r in group), key=lambda r: r.id)
    if seeds is not None and frames:
        command, no_command = submit_command(pilot, arms, seeds, frames, tag)
    within = None
    if budget is not None:
        part = part or (tuple(arms[:2]) if len(arms) >= 2 else None)
        within = _within_budget(budget, hours, seeds, part, sd, effect, claims, frames, fps,
                                pilot, tag)  # fmt: skip
    return {
        "metric": metric,
        "split": split,
        "arms": rows,
        "seed_sd": sd,
        "effect": effect,
        "claims": claims,
        "alpha": alpha,
        "power": stats.POWER,
        "seeds_per_arm": seeds,
        "frames_per_run": frames,
        "frames_per_second": fps,
        "runs": None if seeds is None else len(arms) * seeds,
        "hours": hours,
        "command": command,
        "no_command": None if command else no_command,
        "budget": within,
    }


def _within_budget(
    budget: float, hours: float | None, study_seeds: int | None, part: tuple[str, str] | None,
    sd: float, effect: float, claims: int, frames: int | None, fps: float | None,
    pilot: list[Run], tag: str,
) -> dict:  # fmt: skip
    """Whether the study fits in ``budget`` hours (None: its hours are unknown), and where it
    does not, the largest part that answers one claim A:B: as many seeds a side as fit (one
    run at a time at the pilot's speed; no more than the study's own), the difference they
    find with 80 % power and their power for ``effect`` at alpha 0.05 (the claim registered on
    its own) and at 0.05 / claims (the first, strictest step of the family's Holm), and the
    command that queues them: the study's first seeds of those arms, tagged as the study and
    as the part. The same keys whatever the case (None where there is no part, ``why_not``
    says why)."""
    out: dict = {
        "hours": budget, "fits": None if hours is None else hours <= budget,
        "part": list(part) if part else None, "why_not": None, "hours_per_run": None,
        "seeds_per_arm": None, "runs": None, "part_hours": None, "detectable_alone": None,
        "power_alone": None, "detectable_in_family": None, "power_in_family": None,
        "command": None, "no_command": None,
    }  # fmt: skip
    if out["fits"]:
        out["why_not"] = "the whole study fits"
        return out
    if part is None:
        out["why_not"] = "a claim needs two arms and the study has one"
        return out
    if not frames or not fps:
        out["why_not"] = "the pilot's frames per run or speed is unknown"
        return out
    hours_per_run = frames / fps / 3600
    seeds = min(int(budget / hours_per_run) // 2, study_seeds or stats.MOST_SEEDS)
    out |= {"hours_per_run": hours_per_run, "seeds_per_arm": seeds, "runs": 2 * seeds,
            "part_hours": 2 * seeds * hours_per_run}  # fmt: skip
    if seeds < 2:
        out["why_not"] = (
            f"{budget:g} hours fit {int(budget / hours_per_run)} runs of {hours_per_run:.3g} "
            "hours: a Welch test needs 2 seeds a side"
        )
        return out
    for name, alpha in (("alone", stats.ALPHA), ("in_family", stats.ALPHA / claims)):
        out[f"detectable_{name}"] = stats.detectable_difference(sd, seeds, alpha=alpha)
        out[f"power_{name}"] = stats.welch_power(effect, sd, seeds, alpha=alpha)
    out["command"], out["no_command"] = submit_command(
        pilot, list(part), seeds, frames, tag, also=f"{tag}-{part[0]}-{part[1]}"
    )
    return out


def markdown(p: dict) -> str:
    lines = [
        f"Pilot ({p['split']} {p['metric'].upper()}, points):",
        "",
        "| arm | pilot runs | mean | SD | in the study |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in p["arms"]:
        mean = "—" if row["mean"] is None else f"{row['mean']:.1f}"
        sd = "—" if row["sd"] is None else f"{row['sd']:.1f}"
        study = "yes" if row["in_study"] else "no"
        lines.append(f"| {row['arm']} | {len(row['runs'])} | {mean} | {sd} | {study} |")
    seeds = p["seeds_per_arm"]
    lines += [
        "",
        f"Seed SD pooled over the arms: {p['seed_sd']:.2f} points. To find a true difference of "
        f"{p['effect']:g} points with {100 * p['power']:.0f} % power (Welch, alpha "
        f"{p['alpha']:.3g} = 0.05 / {p['claims']} claims, Holm's first step): "
        + (f"**{seeds} seeds per arm**" if seeds else f"more than {stats.MOST_SEEDS:,} seeds"),
    ]
    if p["hours"] is not None:
        lines.append(
            f"{p['runs']} runs of {p['frames_per_run']:,} frames at {p['frames_per_second']:,.0f}"
            f" frames/s (the pilot's median): **{p['hours']:,.3g} hours** one run at a time on "
            "the machine the pilot trained on."
        )
    if p["command"]:
        lines += ["", "Queue it (`--dry-run` first lists the runs and the queue's forecast):", "",
                  f"    {p['command']}"]  # fmt: skip
    else:
        lines += ["", f"No command to queue it: {p['no_command']}."]
    if p["budget"] is not None:
        lines += ["", *_budget_lines(p, p["budget"])]
    return "\n".join(lines) + "\n"


def _budget_lines(p: dict, b: dict) -> list[str]:
    if b["fits"] is None:
        head = f"Within {b['hours']:g} hours: whether the whole study fits is unknown."
    elif b["fits"]:
        return [f"Within {b['hours']:g} hours: the whole study fits ({p['hours']:,.3g} hours)."]
    else:
        head = (
            f"Within {b['hours']:g} hours: the whole study does not fit ({p['hours']:,.3g} hours)."
        )
    if b["seeds_per_arm"] is None or b["seeds_per_arm"] < 2:
        what = f" answering {':'.join(b['part'])}" if b["part"] else ""
        return [head, f"No part{what} fits: {b['why_not']}."]
    a, c = b["part"]
    n = b["seeds_per_arm"]
    lines = [
        head + f" The largest part that answers one claim, {a}:{c}: **{n} seeds per arm**, "
        f"{b['runs']} runs, {b['part_hours']:,.3g} hours. With 80 % power it finds a true "
        f"difference of {b['detectable_alone']:.1f} points registered on its own (alpha 0.05; "
        f"power {100 * b['power_alone']:.0f} % for {p['effect']:g}), "
        f"{b['detectable_in_family']:.1f} at worst as a claim of the family (Holm's first step, "
        f"alpha {p['alpha']:.3g}; power {100 * b['power_in_family']:.0f} %). Its runs are the "
        f"study's seeds 0-{n - 1} of these two arms, tagged as the study too: the rest of the "
        f"study starts them at seed {n} (`--set seed={n}`).",
    ]
    if b["command"]:
        lines += ["", "Queue that part:", "", f"    {b['command']}"]
    else:
        lines += ["", f"No command to queue that part: {b['no_command']}."]
    return lines
