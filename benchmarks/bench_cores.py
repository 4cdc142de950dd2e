"""How much N cores of this machine give on perfectly parallel work: the ceiling of any scaling.

Issue 41 asks first visits to scale to >= 0.8 N times one core's rate. On a VM the N virtual
cores need not be N whole cores (two may be threads of one physical core, or the host may be
busy), and no code scales past what the machine gives. This measures that ceiling with work
that shares nothing: N forked processes, each computing the same amount on its own (no pipes,
no locks, no shared tables), started together at a barrier, against one process alone, for

* ``python``: a pure-Python loop (the interpreter alone, no memory traffic),
* ``sound``: the sound's part of 32 first visits (batched_audio.spectrograms on 8 rows, 4
  times: the 88,200-point FFT convolution and the STFT at 44.1 kHz, one thread), on synthetic
  RIRs and clips,
* ``first-visit``: whole unheard first visits (RIR + sound's part) at random replica-like train
  goals, poses and sounds, computed in the process on one thread (compute_missing), new poses
  every round (nothing held).

Alone and together alternate within each round (the VM's speed drifts); medians over rounds.
The result per workload: N processes' throughput over one's (N x the work / the time from the
first start to the last end, over the work / the lone process's time). Each process does an
untimed unit first (a forked child's copy-on-write faults, FFT plans).

    python benchmarks/bench_cores.py [--rounds 7] [--workloads python,sound,first-visit]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import queue
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# One thread per process everywhere: each process is one core's worth of work.
os.environ.update(AVNAV_SIM_THREADS="1", AVNAV_SIM_PROCESSES="0", AVNAV_SPECTRA_GB="0",
                  OMP_NUM_THREADS="1")  # fmt: skip

import numpy as np  # noqa: E402
from machine import describe, save  # noqa: E402
from scratch import scratch_folder  # noqa: E402

WORKLOADS = ("python", "sound", "first-visit")


def python_work(_round: int, _worker: int):
    return _python_loop


def _python_loop() -> None:
    total = 0
    for i in range(3_000_000):
        total += i * i


def sound_work_factory():
    from trainer.sim.batched_audio import full_spectrum, spectrograms
    from trainer.sim.observations import audio_fft_size

    fs = 44_100
    n = audio_fft_size(fs)
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((8, 2, fs)) * np.exp(-np.arange(fs) / 4000)).astype(np.float32)
    clips = [full_spectrum(np.fft.rfft(rng.standard_normal(fs), n), n) for _ in range(8)]

    def run() -> None:
        for _ in range(4):
            spectrograms(rirs, clips, fs)

    return lambda _round, _worker: run


def first_visit_work_factory():
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_sim import _fresh_first_visits, random_jobs

    from trainer.sim.env import AudioGoalCore
    from trainer.sim.observations import audio_fft_size, compute_missing

    core = AudioGoalCore(
        dataset="replica-like", split="train", sounds="unheard", visual="none", num_agents=1
    )
    for scene_id in core.scene_ids:  # built before the fork: every process inherits them
        core.dataset.acoustics(scene_id)
    for sound in core.sound_names:
        core.dataset.sounds.spectrum(sound, audio_fft_size(core.dataset.fs))

    def prepare(round_: int, worker: int):
        """A step's first visits at new poses, their tables opened (a run opens one per
        episode, not per visit): what is timed is computing them."""
        _fresh_first_visits(core)
        rng = np.random.default_rng(1000 * round_ + worker)  # its own poses, new each round
        jobs = random_jobs(core, rng, 16)
        return lambda: compute_missing(jobs)

    return prepare


def _child(prepare, round_: int, worker: int, barrier, results) -> None:
    # Untimed: one unit first (a forked child's copy-on-write faults on what it inherited,
    # FFT plans; forked together, children fault on the same pages and wait on each other),
    # then what the timed unit needs made.
    prepare(round_, worker + 100)()
    work = prepare(round_, worker)
    barrier.wait()
    start = time.perf_counter()  # CLOCK_MONOTONIC: one clock for all processes (Linux)
    work()
    results.put((start, time.perf_counter()))


def timed(work, round_: int, processes: int) -> float:
    """Seconds from the first start to the last end of ``processes`` forked processes doing
    one unit of work each, released together (a process that gets its core late counts its
    wait)."""
    ctx = mp.get_context("fork")
    barrier, results = ctx.Barrier(processes, timeout=120), ctx.Queue()
    children = [
        ctx.Process(target=_child, args=(work, round_, i, barrier, results), daemon=True)
        for i in range(processes)
    ]
    try:
        for c in children:
            c.start()
        spans, waited = [], 0
        while len(spans) < processes:
            try:
                spans.append(results.get(timeout=1))
            except queue.Empty:
                waited += 1
                codes = [c.exitcode for c in children]
                if any(code not in (None, 0) for code in codes) or waited > 600:
                    raise SystemExit(
                        f"bench_cores: a process failed (exit codes {codes})"
                    ) from None
        return max(end for _, end in spans) - min(start for start, _ in spans)
    finally:
        for c in children:
            if c.is_alive():
                c.terminate()
            c.join()


def measure(work, rounds: int, processes: int) -> dict:
    alone, together = [], []
    for r in range(rounds + 1):  # round 0 warms up, untimed
        order = [1, processes] if r % 2 else [processes, 1]
        got = {n: timed(work, r, n) for n in order}
        if r:
            alone.append(got[1])
            together.append(got[processes])
    one, n = statistics.median(alone), statistics.median(together)
    return {
        "processes": processes,
        "alone_s": one,
        "together_s": n,
        "speedup": processes * one / n,
        "speedups_per_round": [processes * a / b for a, b in zip(alone, together, strict=True)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--processes", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--workloads", default=",".join(WORKLOADS), help="comma list")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    chosen = args.workloads.split(",")
    unknown = set(chosen) - set(WORKLOADS)
    if unknown:
        parser.error(f"--workloads: unknown {sorted(unknown)}; choose from {', '.join(WORKLOADS)}")
    if args.rounds < 1 or args.processes < 2:
        parser.error("--rounds must be at least 1 and --processes at least 2")
    os.environ.setdefault("AVNAV_CACHE", str(scratch_folder("avnav-bench-cores-")))
    factories = {
        "python": lambda: python_work,  # each: (round, worker) -> the work to time
        "sound": sound_work_factory,
        "first-visit": first_visit_work_factory,
    }
    results = {"machine": describe(), "workloads": {}}
    print("machine:", json.dumps(results["machine"]))
    for name in chosen:
        r = measure(factories[name](), args.rounds, args.processes)
        results["workloads"][name] = r
        print(
            f"{name:12s} 1 process {r['alone_s'] * 1e3:7.1f} ms, {args.processes} at once"
            f" {r['together_s'] * 1e3:7.1f} ms each: {r['speedup']:.2f}x one's throughput"
            f" (rounds {min(r['speedups_per_round']):.2f}-{max(r['speedups_per_round']):.2f}x)",
            flush=True,
        )
    if args.json:
        save(results, args.json)


if __name__ == "__main__":
    main()
