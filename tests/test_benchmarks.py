"""The benchmark scripts keep working: bench_gpu.sh as a CPU dry run, time-to-result sums."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_time_to_result as ttr  # noqa: E402


def test_bench_gpu_dry_run_on_cpu(tmp_path):
    out = tmp_path / "gpu.json"
    r = subprocess.run(
        [
            "bash",
            "benchmarks/bench_gpu.sh",
            "--device",
            "cpu",
            "--dry-run",
            "--envs",
            "16",
            "32",
            "--e2e-envs",
            "16",
            "--json",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "AVNAV_SIM_THREADS": "1"},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "16 envs: network" in r.stdout and "32 envs: network" in r.stdout
    rows = json.loads(out.read_text())["rows"]
    assert [row["envs"] for row in rows] == [16, 32]
    assert rows[0]["network_fps"] > 0 and rows[0]["heard_fps"] > 0 and rows[0]["unheard_fps"] > 0
    assert 0 < rows[0]["heard_sim_share"] < 1 and 0 < rows[0]["unheard_sim_share"] < 1
    assert rows[0]["unheard_over_heard"] == rows[0]["unheard_fps"] / rows[0]["heard_fps"]
    assert "heard_fps" not in rows[1]
    # A CUDA run on a machine without CUDA says so in one line, not a traceback.
    if not torch.cuda.is_available():
        r = subprocess.run(
            ["bash", "benchmarks/bench_gpu.sh", "--device", "cuda", "--dry-run"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 1
        assert "no CUDA device is available" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("ending", ["exit", "raise"])
def test_a_benchmark_s_scratch_folders_go_when_it_exits(tmp_path, ending):
    """Run folders and caches of a benchmark run by hand are removed at its exit, also when
    it fails (before, each run left up to hundreds of MB in /tmp)."""
    code = (
        "import sys; from scratch import scratch_folder, scratch_api_env\n"
        "a = scratch_folder('avnav-bench-x-'); (a / 'run').mkdir()\n"
        "(a / 'run' / 'f').write_text('1')\n"
        "b = scratch_api_env('avnav-bench-y-'); (b / 'experiments.db').write_text('')\n"
        "print(a, b, flush=True)\n"
        f"{'raise RuntimeError(1)' if ending == 'raise' else 'sys.exit(0)'}\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT / "benchmarks",
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "TMPDIR": str(tmp_path)},
    )
    assert r.returncode == (1 if ending == "raise" else 0), r.stderr
    a, b = map(Path, r.stdout.split())
    assert a.parent == tmp_path and b.parent == tmp_path  # they were made, in the temp folder
    assert not a.exists() and not b.exists() and list(tmp_path.iterdir()) == []


def test_bench_cores_measures_the_machine_s_ceiling_and_refuses_unknown_work(tmp_path):
    out = tmp_path / "cores.json"
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_cores.py", "--workloads", "python,sound,first-visit",
         "--rounds", "1", "--processes", "2", "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "TMPDIR": str(tmp_path)},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["machine"]["cores"] >= 1
    assert set(result["workloads"]) == {"python", "sound", "first-visit"}
    for name, row in result["workloads"].items():
        assert row["processes"] == 2 and row["alone_s"] > 0 and row["together_s"] > 0, name
        assert len(row["speedups_per_round"]) == 1 and f"{name} " in r.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["cores.json"]  # its cache went at exit
    bad = subprocess.run(
        [sys.executable, "benchmarks/bench_cores.py", "--workloads", "python,nope"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert bad.returncode == 2 and "unknown ['nope']" in bad.stderr


def test_bench_sim_parts_across_processes_run_and_put_the_settings_back(tmp_path):
    """The parts that time first visits across worker processes (pool, shares, scaling),
    tiny: their numbers, and
    the $AVNAV_* settings as they were (bench_sim pins one thread at import)."""
    code = (
        "import json, os, bench_sim\n"
        "out = bench_sim.pool_efficiency(share=2, repeats=1)\n"
        "out |= bench_sim.shares_per_worker(batch=4, repeats=1, counts=(1, 2))\n"
        "out |= bench_sim.first_visit_scaling(batch=4, repeats=1, steps=3)\n"
        "out['env'] = {k: v for k, v in os.environ.items() if k.startswith('AVNAV_SIM')"
        " or k == 'AVNAV_SPECTRA_GB'}\n"
        "print(json.dumps(out))\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVNAV_SIM")}
    env |= {"AVNAV_CACHE": str(tmp_path / "cache"), "AVNAV_SPECTRA_GB": "7"}
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT / "benchmarks",
                       capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("pool/this_process_ms_per_2", "pool/1_worker_ms_per_2", "pool/2_workers_ms_per_2",
                "shares/1_core_ms_per_obs", "shares/1_a_worker_ms_per_obs",
                "shares/2_a_worker_ms_per_obs", "scaling/2_processes/whole_ms_per_obs",
                "scaling/2_processes/vector_4_cold_steps_per_s"):  # fmt: skip
        assert out[key] > 0, key
    assert out["pool/2_workers_over_1_worker"] == pytest.approx(
        2 * out["pool/1_worker_ms_per_2"] / out["pool/2_workers_ms_per_2"]
    )
    assert out["env"] == {"AVNAV_SIM_THREADS": "1", "AVNAV_SPECTRA_GB": "7"}


def test_time_to_result_counts_training_time_until_the_first_check_over_target():
    per_update = 1000
    lines = [
        {"update": 1, "env_steps": 1000, "perf/fps": 100.0},  # 10 s
        {"update": 2, "env_steps": 2000, "perf/fps": 50.0},  # 20 s
        {"update": 2, "env_steps": 2000, "val/spl": 0.41, "perf/eval_seconds": 60.0},
        {"update": 3, "env_steps": 3000, "perf/fps": 100.0},  # 10 s
        {"update": 3, "env_steps": 3000, "val/spl": 0.62, "perf/eval_seconds": 60.0},
        {"update": 4, "env_steps": 4000, "perf/fps": 100.0},
        {"update": 4, "env_steps": 4000, "val/spl": 0.70, "perf/eval_seconds": 60.0},
    ]
    got = ttr.time_to_result(lines, 0.60, per_update)
    assert got["reached"] and got["update"] == 3 and got["frames"] == 3000
    assert got["train_minutes"] == pytest.approx(40 / 60)
    assert got["eval_minutes"] == pytest.approx(2.0)
    # Never reached: censored at the run's end, with all of its training time.
    never = ttr.time_to_result(lines, 0.9, per_update)
    assert not never["reached"] and never["update"] == 4
    assert never["train_minutes"] == pytest.approx(50 / 60)
    # A run stopped early by --max-frames: the stop rule fires at the first check past it.
    assert not ttr.should_stop(lines[:3], 0.60, None)
    assert ttr.should_stop(lines[:3], 0.60, 2000)
    assert not ttr.should_stop(lines[:3], 0.60, 2001)
    assert ttr.should_stop(lines[:5], 0.60, None)  # 0.62 >= 0.60
    assert not ttr.should_stop(lines[:2], 0.60, 1000)  # no check yet


def test_time_to_result_summary_medians_and_speedup():
    def run(side, seed, minutes, final):
        return {
            "side": side,
            "seed": seed,
            "done": True,
            "train_fps_mean": 100.0,
            "final_val_spl": final,
            "result": {
                "reached": True,
                "frames": 1000 * minutes,
                "train_minutes": minutes,
                "eval_minutes": 1.0,
            },
        }

    results = {
        f"{s}-{i}": run(s, i, m, f)
        for s, ms, fs in (
            ("baseline", (40, 20, 60), (0.60, 0.62, 0.64)),
            ("candidate", (10, 5, 30), (0.63, 0.61, 0.65)),
        )
        for i, (m, f) in enumerate(zip(ms, fs, strict=True))
    }
    sides = {"baseline": {"preset": "a"}, "candidate": {"preset": "b"}}
    summary = ttr.summarise(results, sides, 0.6, full=True)
    assert summary["sides"]["baseline"]["median_train_minutes"] == 40
    assert summary["sides"]["candidate"]["median_train_minutes"] == 10
    assert summary["speedup_median"] == pytest.approx(4.0)
    assert summary["final_val_spl_difference"]["mean"] == pytest.approx(0.01)


def test_bench_results_times_the_compare_page_on_imported_bundles(tmp_path, store):
    """Four finished runs as bundles: the script imports them into its own database and times
    each endpoint (all answered 200, else it stops); a folder without bundles is refused."""
    from conftest import finished_runs

    from backend.bundles import export_runs

    export_runs(store, finished_runs(store), tmp_path / "bundles")
    out = tmp_path / "results.json"
    args = ["--bundles", str(tmp_path / "bundles"), "--repeats", "2", "--json", str(out)]
    r = subprocess.run([sys.executable, "benchmarks/bench_results.py", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(out.read_text())
    # A bundle keeps the test records (3 draws of 4 episodes, 1 probed), not the val one.
    assert result["runs"] == 4 and result["evaluated_episodes"] == 4 * 13
    assert len(result["endpoints"]) == 6
    assert all(t["n"] == 2 and t["p95_ms"] >= t["p50_ms"] > 0 for t in result["endpoints"].values())
    r = subprocess.run([sys.executable, "benchmarks/bench_results.py", "--bundles", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 2 and "no manifest.json there" in r.stderr


def test_bench_eval_envs_plays_each_count_round_by_round(tmp_path):
    out = tmp_path / "envs.json"
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_eval_envs.py", "--preset", "smoke", "--split", "val"]
        + ["--episodes", "4", "--envs", "2", "4", "--rounds", "2", "--json", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(out.read_text())
    assert [(row["round"], row["envs"]) for row in result["rows"]] == [
        (0, 2),
        (0, 4),
        (1, 2),
        (1, 4),
    ]
    assert all(row["episodes_per_min"] > 0 and row["agent_steps"] > 0 for row in result["rows"])
    assert result["machine"]["cores"] >= 1 and result["episodes"] == 4
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_eval_envs.py", "--preset", "smoke", "--envs", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "every --envs and --rounds at least 1" in r.stderr


@pytest.mark.parametrize(
    ("policy", "expected"), [("idle", os.SCHED_IDLE), ("nice", os.SCHED_OTHER)]
)
def test_fanout_clients_run_under_the_policy_asked_for(policy, expected):
    """bench_api.py's clients stand for browsers elsewhere: the process they run in is
    scheduled as --clients says (nice 19, or SCHED_IDLE that never preempts training)."""
    import bench_api

    probe = "import os; print(os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))"
    r = subprocess.run(
        [sys.executable, "-c", probe],
        preexec_fn=bench_api.CLIENT_POLICIES[policy],
        capture_output=True,
        text=True,
        check=True,
    )
    scheduler, nice = map(int, r.stdout.split())
    assert scheduler == expected
    assert nice == (19 if policy == "nice" else os.getpriority(os.PRIO_PROCESS, 0))


def test_bench_eta_replays_a_finished_run_s_timings(tmp_path):
    """A run trained as a worker trains it (database, run folder, worker.log): the replay finds
    its val checks and final phases in order, and what the ETA said against the time left."""
    import bench_eta

    from backend.db_sink import DBSink
    from backend.store import Store
    from trainer.console_sink import ConsoleSink
    from trainer.presets import preset_config
    from trainer.tracking import FanOut, JsonlSink
    from trainer.train import train

    url = f"sqlite:///{tmp_path}/eta.db"
    store = Store(url)
    config = preset_config("smoke", num_updates=4, eval_interval=2, eval_episodes=2,
                           test_episodes=2, test_draws=2, probe="shuffle")  # fmt: skip
    (run_id,) = store.create_runs([config])
    assert store.claim("w1").id == run_id
    out = tmp_path / "run"
    store.set_paths(run_id, str(out), str(out / "recording.rrd"))
    with open(tmp_path / "log.txt", "w") as log:
        sinks = FanOut(JsonlSink(out), DBSink(store, run_id, "w1"), ConsoleSink(log))
        assert train(config, out, sinks).status == "finished"
        sinks.close()
    (out / "worker.log").write_text((tmp_path / "log.txt").read_text())
    store.finish(run_id, "finished", progress=1.0)
    run = store.get_run(run_id)
    events, end = bench_eta.timeline(store, run)
    begun = [(e[2], e[3], e[4]) for e in events if e[0] == "begin"]
    assert begun == [("val", 2, 0), ("val", 2, 0), ("final", 4, 0), ("final", 4, 1),
                     ("final", 4, 2)]  # fmt: skip
    assert [e[2] for e in events if e[0] == "update"] == [1, 2, 3, 4]
    assert events[-1][1] == pytest.approx(end)  # the last count: when the last probe ended
    assert [e[2] for e in events if e[0] == "count"][-1] == 4  # each phase counted to its end
    result = bench_eta.replay(store, run)
    assert [row["share"] for row in result["rows"]] == list(bench_eta.SHARES)
    assert all(row["actual_min"] > 0 for row in result["rows"])
    assert result["rows"][-1]["eta_min"] is not None
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_eta.py", "--db", url, "--runs", "99"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1 and "run 99 is not a finished run" in r.stderr


def test_bench_forecast_times_each_run_by_those_finished_before_it(tmp_path):
    """Three runs one after another (10, 20, 40 min) and one imported from a bundle: the first
    has nothing to be timed by, the second is timed by the first, the third by the median of
    both; the imported one counts with --imported only."""
    from datetime import timedelta

    import bench_forecast
    from conftest import finished_like
    from sqlalchemy import update

    from backend.models import Run
    from backend.store import Store, utcnow

    url = f"sqlite:///{tmp_path}/forecast.db"
    store = Store(url)
    ids = finished_like(store, [600.0, 1200.0, 2400.0, 60.0])
    start = utcnow() - timedelta(hours=5)
    with store.write() as s:
        for run, (begin, took) in zip(ids, [(0, 600), (700, 1200), (2000, 2400)], strict=False):
            s.execute(
                update(Run)
                .where(Run.id == run)
                .values(started_at=start + timedelta(seconds=begin),
                        finished_at=start + timedelta(seconds=begin + took))
            )  # fmt: skip
        s.execute(update(Run).where(Run.id == ids[3]).values(run_dir=None, trained_seconds=0))
    assert len(bench_forecast.replay(store, imported=True)) == 4
    rows = bench_forecast.replay(store)
    assert [r["took_min"] for r in rows] == [10.0, 20.0, 40.0]
    assert [r["expected_min"] for r in rows] == [None, 10.0, 15.0]
    assert [r["from_runs"] for r in rows] == [0, 1, 2]
    summary = bench_forecast.summary(rows)
    assert summary["timed"] == 2 and summary["median_ratio"] == pytest.approx((0.5 + 0.375) / 2)
    assert summary["worst_factor_off"] == pytest.approx(1 / 0.375)
    empty = f"sqlite:///{tmp_path}/empty.db"
    Store(empty)
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_forecast.py", "--db", empty],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1 and "finished in one attempt: nothing to replay" in r.stderr


def test_bench_forecast_times_one_forecast_over_a_database_of_runs():
    import bench_forecast

    result = bench_forecast.cost(finished=30, queued=4, kinds=3, calls=2)
    assert (result["finished"], result["queued"], result["kinds"]) == (30, 4, 3)
    assert 0 < result["median_seconds"] < 60


def test_bench_audio_paths_times_both_halves_and_compares_torch(tmp_path):
    out = tmp_path / "paths.json"
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_audio_paths.py", "--rows", "2", "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["machine"]["cores"] >= 1 and result["rows"] == 2
    assert 0 < result["tail_ms"] < result["rir_ms"] and 0 < result["arrivals_ms"] < result["rir_ms"]
    assert result["sound_numpy_ms"] > 0 and result["sound_torch_ms"] > 0
    assert result["torch_max_abs_diff_log1p"] < 1e-4
