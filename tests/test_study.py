"""`avnav study`: claims between fusions of tagged runs, tested as one Holm family."""

from __future__ import annotations

import json
import shlex

import numpy as np
import pytest
from conftest import episode_row

from backend.cli import main as backend_main
from backend.store import Store
from backend.study import (
    Claim,
    family,
    markdown,
    sensitivity_markdown,
    sensitivity_rows,
    study_runs,
    verdict,
)
from trainer import stats
from trainer.presets import preset_config

EPISODES = 6


def make_study(store: Store, means: dict[str, float], seeds: int = 3, tag: str = "study:t"):
    """Finished unheard runs per fusion, their test SPL per episode around ``means``."""
    rng = np.random.default_rng(1)
    ids = {}
    for fusion, mean in means.items():
        configs = [
            preset_config("smoke", fusion=fusion, sounds="unheard", seed=s) for s in range(seeds)
        ]
        ids[fusion] = store.create_runs(configs, preset="smoke", tags=[tag])
        for run in ids[fusion]:
            spl = np.clip(mean + rng.normal(0, 0.02, EPISODES), 0, 1)
            store.add_episodes(
                run,
                [
                    episode_row(str(k), float(v), split="test", sounds="unheard")
                    for k, v in enumerate(spl)
                ],
            )
            store.finish(run, "finished")
    return ids


def test_a_family_of_two_claims_gets_holm_adjusted_verdicts(store: Store):
    ids = make_study(store, {"crfn": 0.60, "concat": 0.40, "crfn-nofc": 0.60})
    (other,) = store.create_runs([preset_config("smoke", fusion="concat", sounds="unheard")])
    store.finish(other, "finished")  # not tagged: not in the study
    runs = study_runs(store, "study:t", "unheard")
    assert {f: [r.id for r in rs] for f, rs in runs.items()} == ids
    results = family(store, runs, [Claim("crfn", "concat"), Claim("crfn", "crfn-nofc")], margin=5)
    p = [r["p"] for r in results]
    assert [r["p_holm"] for r in results] == pytest.approx(stats.holm(p))
    assert min(r["p_holm"] for r in results) == pytest.approx(min(1, 2 * min(p)))
    assert results[0]["difference"]["mean"] == pytest.approx(20, abs=3)
    assert [r["verdict_word"] for r in results] == ["better", "equivalent"]
    table = markdown(results)
    assert table.count("\n") == 4 and "**better**" in table and "**equivalent**" in table
    assert "CRFN (β=0.2) − AV-Nav (concat) (test SPL)" in table


def test_verdict_words_follow_the_preregistered_rule():
    assert verdict(+3.0, 0.01, 0.9, 0.05) == "better"
    assert verdict(-3.0, 0.01, 0.9, 0.05) == "worse"
    assert verdict(+0.5, 0.40, 0.01, 0.05) == "equivalent"
    assert verdict(+1.5, 0.20, 0.30, 0.05) == "inconclusive"


def test_the_cli_prints_the_family_and_says_what_is_missing(store: Store, capsys, settings):
    make_study(store, {"crfn": 0.55, "concat": 0.45})
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn:concat"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("| claim |") and "AV-Nav (concat)" in out
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn:crfn-nofc"]) == 2
    assert "no finished crfn-nofc runs (runs: crfn (3), concat (3))" in capsys.readouterr().err
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn"]) == 2
    assert "write it as A:B" in capsys.readouterr().err


def test_sensitivity_says_what_the_family_could_find_and_what_more_seeds_would(store: Store):
    make_study(store, {"crfn": 0.60, "concat": 0.40, "crfn-nofc": 0.60})
    runs = study_runs(store, "study:t", "unheard")
    claims = [Claim("crfn", "concat"), Claim("crfn", "crfn-nofc")]
    results = family(store, runs, claims, margin=5)
    rows = sensitivity_rows(results, plan_seeds=10, plan_effect=3.0)
    for r, row in zip(results, rows, strict=True):
        sd = stats.pooled_sd([r["a_runs"], r["b_runs"]])
        assert row["seed_sd"] == pytest.approx(sd) and row["alpha"] == pytest.approx(0.025)
        assert (row["n_a"], row["n_b"]) == (3, 3)
        assert stats.welch_power(row["detectable"], sd, 3, 3, 0.025) == pytest.approx(0.8)
        assert row["detectable_planned"] < row["detectable"]  # more seeds find less
        n = row["seeds_needed"]
        assert n > 2 and stats.welch_power(3.0, sd, n, n, 0.025) >= 0.8
        assert stats.welch_power(3.0, sd, n - 1, n - 1, 0.025) < 0.8
    table = sensitivity_markdown(rows)
    assert table.count("\n") == 4 and "with 10 seeds a side" in table
    assert "seeds a side for 3 points" in table and "80 % power (α = 0.025)" in table
    assert all(len(line.split("|")) == 8 for line in table.splitlines())  # 6 columns each
    # Without a plan: 4 columns. A claim with one seed a side, or with its seeds all alike,
    # has no spread to go on, and says which.
    plain = sensitivity_rows(results)
    assert all(len(line.split("|")) == 6 for line in sensitivity_markdown(plain).splitlines())
    one = dict(results[0], a_runs=[50.0], b_runs=[40.0, 45.0])
    alike = dict(results[0], a_runs=[50.0, 50.0], b_runs=[40.0, 40.0])
    text = sensitivity_markdown(sensitivity_rows([one, alike]))
    assert "— (needs 2 seeds a side) | 1 vs 2 | — |" in text and "— (no spread) | 2 vs 2" in text


def test_the_cli_prints_the_sensitivity_and_refuses_a_plan_it_cannot_use(
    store: Store, capsys, settings
):
    make_study(store, {"crfn": 0.55, "concat": 0.45})
    args = ["study", "--tag", "study:t", "--claim", "crfn:concat"]
    assert backend_main([*args, "--plan-seeds", "8"]) == 0
    out = capsys.readouterr().out
    assert "| claim | seed SD, pooled (points) |" in out and "with 8 seeds a side" in out
    assert "seeds a side for" not in out  # no --plan-effect: no such column
    assert backend_main([*args, "--plan-effect", "4", "--json"]) == 0
    (claim,) = json.loads(capsys.readouterr().out)
    assert claim["sensitivity"]["plan_effect"] == 4 and claim["sensitivity"]["seeds_needed"] >= 2
    assert backend_main([*args, "--plan-seeds", "1"]) == 2
    assert "--plan-seeds 1: a Welch test needs 2 seeds a side" in capsys.readouterr().err
    assert backend_main([*args, "--plan-effect", "-3"]) == 2
    assert "--plan-effect -3: must be a positive difference" in capsys.readouterr().err


def _welch_power_by_simulation(effect: float, sd: float, n: int, alpha: float) -> float:
    """How often Welch's test over n vs n normal seeds rejects, by brute force."""
    rng = np.random.default_rng(n)
    a = rng.normal(effect, sd, (20_000, n))
    b = rng.normal(0.0, sd, (20_000, n))
    from scipy import stats as sps

    return float(np.mean(sps.ttest_ind(a, b, axis=1, equal_var=False).pvalue < alpha))


def _pilot(store: Store, tag: str, **fields) -> None:
    """Finished unheard smoke-preset pilot runs, 3 seeds of crfn and concat, ``fields`` set
    beyond the preset as a pilot's registered settings are, scored on test."""
    rng = np.random.default_rng(2)
    for fusion, mean in (("crfn", 0.5), ("concat", 0.45)):
        configs = [
            preset_config("smoke", fusion=fusion, sounds="unheard", seed=s, **fields)
            for s in range(3)
        ]
        for run in store.create_runs(configs, preset="smoke", tags=[tag]):
            spl = np.clip(mean + rng.normal(0, 0.02, EPISODES), 0, 1)
            rows = [episode_row(str(k), float(v), split="test", sounds="unheard")
                    for k, v in enumerate(spl)]  # fmt: skip
            store.add_episodes(run, rows)
            store.finish(run, "finished")


def test_the_plan_s_command_queues_the_pilot_s_settings_for_the_study_s_arms(
    store: Store, capsys, settings
):
    """The one command the plan ends with: run with --dry-run it lists arms x seeds runs whose
    every field is the pilot's, but the fusion, the seed and the length the plan asks for."""
    _pilot(store, "study:p-pilot", eval_episodes=5, lr=0.0004)
    args = ["study", "plan", "--tag", "study:p-pilot", "--effect", "2", "--claims", "2",
            "--arms", "crfn,concat,crfn-fixed", "--frames", "1000"]  # fmt: skip
    assert backend_main([*args, "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    command, n = plan["command"], plan["seeds_per_arm"]
    assert command.startswith(
        "avnav submit --preset smoke --set eval_episodes=5 --set lr=0.0004 --set sounds=unheard "
    )
    assert " --sweep fusion=crfn,concat,crfn-fixed " in command
    assert command.endswith(f" --seeds {n} --tag study:p --name p")  # the pilot's tag, less -pilot
    assert backend_main([*args]) == 0
    assert f"    {command}" in capsys.readouterr().out
    words = shlex.split(command)
    assert words[:2] == ["avnav", "submit"]
    queued = len(store.list_runs())
    assert backend_main([*words[1:], "--dry-run", "--json"]) == 0
    planned = json.loads(capsys.readouterr().out)
    assert len(store.list_runs()) == queued  # a dry run
    pilot = store.list_runs()[0].config
    per_update = pilot["num_envs"] * pilot["rollout_steps"]
    assert planned["planned"] == 3 * n
    for config in planned["configs"]:
        differs = {k for k, v in config.items() if pilot.get(k) != v}
        assert differs <= {"fusion", "seed", "num_updates"}, differs
        assert config["num_updates"] == -(-1000 // per_update)  # at least the frames asked
    assert sorted({c["fusion"] for c in planned["configs"]}) == ["concat", "crfn", "crfn-fixed"]
    assert sorted({c["seed"] for c in planned["configs"]}) == list(range(n))
    # A tag without -pilot: the study's is the tag with -study added.
    _pilot(store, "study:q", eval_episodes=5)
    assert backend_main(["study", "plan", "--tag", "study:q", "--effect", "2"]) == 0
    assert "--tag study:q-study --name q-study" in capsys.readouterr().out
    # A pilot whose runs were set differently has no one command: which field, said; also when
    # the odd one is the first run (the preset's own settings) and the others set more.
    config = preset_config("smoke", fusion="crfn", sounds="unheard", seed=7)
    (odd,) = store.create_runs([config], preset="smoke", tags=["study:r"])
    store.add_episodes(odd, [episode_row(str(k), 0.5, split="test", sounds="unheard")
                             for k in range(EPISODES)])  # fmt: skip
    store.finish(odd, "finished")
    _pilot(store, "study:r", eval_episodes=5)
    assert backend_main(["study", "plan", "--tag", "study:r", "--effect", "2"]) == 0
    out = capsys.readouterr().out
    assert "No command to queue it: the pilot runs differ in eval_episodes" in out
    assert "avnav submit" not in out
    # One finished run a side so far: no spread yet, and what the pilot has is said.
    config = preset_config("smoke", fusion="concat", sounds="unheard")
    (one,) = store.create_runs([config], preset="smoke", tags=["study:one"])
    store.add_episodes(one, [episode_row(str(k), 0.5, split="test", sounds="unheard")
                             for k in range(EPISODES)])  # fmt: skip
    store.finish(one, "finished")
    assert backend_main(["study", "plan", "--tag", "study:one", "--effect", "2"]) == 2
    assert "no arm has 2 test-evaluated pilot runs (concat 1)" in capsys.readouterr().err


def test_a_plan_times_runs_by_the_median_seconds_they_reported(store: Store):
    """A run's speed is its frames over the median seconds of its updates and val checks times
    their number: not its attempts' wall time (pauses, other work beside it), not its last
    update's rate; an imported run carries no trained seconds anyway."""
    from backend import study_plan
    from backend.models import Run

    ids = make_study(store, {"crfn": 0.50, "concat": 0.45}, seeds=2)
    timed, untimed = ids["crfn"][0], ids["concat"][0]
    with store.write() as s:
        for run in s.query(Run):
            run.env_steps, run.trained_seconds, run.fps = 4096, 0.0, 999.0
        s.get(Run, timed).trained_seconds = 1000.0
        s.get(Run, ids["concat"][1]).trained_seconds = 8.0  # no points: its attempts' seconds
    # 4 updates of 2 + 1 s (one paused for 100 s) and a val check of 4 s: 16 s for 4,096
    # frames, 256 frames/s, whatever the attempts' seconds say.
    rollouts = [2.0, 2.0, 100.0, 2.0]
    parts = [(u, 1024 * u, "perf/rollout_seconds", rollouts[u - 1]) for u in range(1, 5)]
    parts += [(u, 1024 * u, "perf/update_seconds", 1.0) for u in range(1, 5)]
    for run in ids["crfn"]:
        store.add_points(run, [*parts, (4, 4096, "perf/eval_seconds", 4.0), (4, 4096, "loss", 9)])
    with store.read() as s:
        assert study_plan._frames_per_second(store, s.get(Run, timed)) == 256
        assert study_plan._frames_per_second(store, s.get(Run, untimed)) == 999  # nothing else
    plan = study_plan.plan(store, study_runs(store, "study:t", "unheard"), effect=2.0, claims=1)
    assert plan["frames_per_second"] == (256 + 512) / 2  # the median of 256, 256, 512, 999


def test_a_plan_sizes_the_study_from_the_pilot_s_spread_and_speed(store: Store, capsys, settings):
    from backend import study_plan

    ids = make_study(store, {"crfn": 0.50, "concat": 0.45, "crfn-nofc": 0.47}, seeds=3)
    with store.write() as s:  # each pilot run trained 4,096 frames in 8 s: 512 frames/s
        from backend.models import Run

        for run in s.query(Run):
            run.env_steps, run.trained_seconds = 4096, 8.0
    runs = study_runs(store, "study:t", "unheard")
    plan = study_plan.plan(store, runs, effect=2.0, claims=2, arms=["crfn", "concat"])
    scores = [row["scores"] for row in plan["arms"]]  # the pilot's arms: all three
    assert [row["arm"] for row in plan["arms"]] == ["concat", "crfn", "crfn-nofc"]
    assert [len(s) for s in scores] == [3, 3, 3]
    assert plan["seed_sd"] == pytest.approx(stats.pooled_sd(scores))
    # The seeds per arm: the fewest with which a simulated Welch test rejects 80 % of the time.
    alpha, sd, n = 0.025, plan["seed_sd"], plan["seeds_per_arm"]
    assert plan["alpha"] == alpha
    simulated = next(
        k for k in range(2, 60) if _welch_power_by_simulation(2.0, sd, k, alpha) >= 0.8
    )
    assert abs(n - simulated) <= 1, (n, simulated)
    pilot = store.get_run(ids["crfn"][0])
    frames = pilot.num_updates * pilot.frames_per_update  # what the pilot runs were set to train
    assert plan["frames_per_second"] == 512 and plan["frames_per_run"] == frames
    assert plan["hours"] == pytest.approx(2 * n * frames / 512 / 3600)
    assert backend_main(["study", "plan", "--tag", "study:t", "--effect", "2", "--claims", "2",
                         "--arms", "crfn,concat"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert f"**{n} seeds per arm**" in out and "| crfn | 3 |" in out
    assert "| crfn-nofc | 3 |" in out and "| no |" in out  # its spread counts, its cost not
    # A study arm the pilot did not run (a control) is costed at the pilot's spread and speed.
    wider = study_plan.plan(store, runs, effect=2.0, claims=2, arms=["crfn", "concat-matched"])
    assert wider["hours"] == pytest.approx(plan["hours"]) and wider["runs"] == 2 * n
    assert backend_main(["study", "plan", "--tag", "none", "--effect", "2"]) == 2
    assert "no finished pilot run" in capsys.readouterr().err
    # A budget: the whole study fits in more hours than it takes ...
    cli = ["study", "plan", "--tag", "study:t", "--effect", "2", "--claims", "2", "--arms",
           "crfn,concat"]  # fmt: skip
    roomy = study_plan.plan(store, runs, effect=2.0, claims=2, arms=["crfn", "concat"],
                            budget=plan["hours"] * 1.01)["budget"]  # fmt: skip
    assert roomy["fits"] is True and roomy["seeds_per_arm"] is None and roomy["command"] is None
    assert backend_main([*cli, "--budget", str(plan["hours"] * 1.01)]) == 0
    assert "the whole study fits" in capsys.readouterr().out
    # ... and in fewer, the largest part answering one claim: as many seeds a side as fit.
    per_run = frames / 512 / 3600
    budget = 9.5 * per_run  # 9 runs' worth: 4 seeds a side
    part = study_plan.plan(store, runs, effect=2.0, claims=2, arms=["crfn", "concat"],
                           budget=budget, part=("concat", "crfn"))["budget"]  # fmt: skip
    assert part["fits"] is False and set(part) == set(roomy)  # the same keys in every case
    assert part["seeds_per_arm"] == 4 and part["runs"] == 8
    assert part["part_hours"] == pytest.approx(8 * per_run)
    assert part["detectable_alone"] == pytest.approx(stats.detectable_difference(sd, 4))
    assert part["detectable_in_family"] == pytest.approx(
        stats.detectable_difference(sd, 4, alpha=0.025)
    )
    assert part["detectable_in_family"] > part["detectable_alone"]
    assert part["power_alone"] == pytest.approx(stats.welch_power(2.0, sd, 4))
    assert part["power_in_family"] == pytest.approx(stats.welch_power(2.0, sd, 4, alpha=0.025))
    assert part["command"], part["no_command"]
    words = shlex.split(part["command"])
    assert words[words.index("--sweep") + 1] == "fusion=concat,crfn"
    assert words[words.index("--seeds") + 1] == "4"
    tags = [words[k + 1] for k, w in enumerate(words) if w == "--tag"]
    assert tags == ["study:next", "study:next-concat-crfn"]  # in the study, and the part
    # Never more seeds a side than the study's own: a five-arm study in 90 % of its hours.
    five = ["crfn", "concat", "crfn-nofc", "crfn-fixed", "concat-matched"]
    whole = study_plan.plan(store, runs, effect=2.0, claims=4, arms=five)
    capped = study_plan.plan(store, runs, effect=2.0, claims=4, arms=five,
                             budget=0.9 * whole["hours"])["budget"]  # fmt: skip
    assert capped["fits"] is False and capped["seeds_per_arm"] == whole["seeds_per_arm"]
    assert backend_main([*cli, "--budget", str(budget)]) == 0
    out = capsys.readouterr().out
    assert "the whole study does not fit" in out and "crfn:concat: **4 seeds per arm**" in out
    assert "Queue that part:" in out and "--sweep fusion=crfn,concat --seeds 4 " in out
    assert "starts them at seed 4 (`--set seed=4`)" in out
    # Too few hours for 2 seeds a side; a part that is not two arms of the study; inf; --part
    # alone.
    assert backend_main([*cli, "--budget", str(3 * per_run)]) == 0
    assert "No part answering crfn:concat fits: " in capsys.readouterr().out
    for bad in ("crfn:crfn-nofc", "crfn:crfn"):
        assert backend_main([*cli, "--budget", "5", "--part", bad]) == 2
        assert "name two different arms of the study A:B (crfn, concat)" in capsys.readouterr().err
    assert backend_main([*cli, "--budget", "inf"]) == 2
    assert "budget inf: give the hours" in capsys.readouterr().err
    assert backend_main([*cli, "--part", "crfn:concat"]) == 2
    assert "--part goes with --budget" in capsys.readouterr().err
    assert backend_main(["study", "--tag", "study:t"]) == 2
    assert "give --tag and at least one --claim" in capsys.readouterr().err
