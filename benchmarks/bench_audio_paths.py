"""The two halves of an unheard first visit on one thread, and the sound's half on a torch device.

    python benchmarks/bench_audio_paths.py [--device cpu|cuda] [--rows 32] [--json OUT]

On replica-like train (44.1 kHz), one scene, 200 random (source, listener, heading) triples:
- the RIR of one heading at a first visit (``AcousticModel.rir``, nothing kept from before),
  and of its parts the diffuse tail (``_tail``: its two einsums over the 7-band noise) and the
  arrivals through the head model (``_render_paths``); ms each;
- the sound's part of ``--rows`` first visits (convolution + STFT, batched_audio): numpy and
  scipy (the CPU default) against the same operations in torch on ``--device`` (what a run on
  CUDA uses, ``use_audio_device``); ms per observation, and the largest difference between
  their spectrograms in log1p units.
Medians of 5 rounds; one thread everywhere (torch, OpenMP, the simulator).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("AVNAV_SIM_THREADS", "1")

import numpy as np  # noqa: E402
from machine import describe, save  # noqa: E402


def timed(fn, rounds: int = 5) -> float:
    """Median seconds of ``rounds`` calls after one untimed."""
    fn()
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu", help="torch device of the sound's part")
    parser.add_argument("--rows", type=int, default=32, help="first visits in the batch")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()

    import torch

    from trainer.sim.batched_audio import full_spectrum, spectrograms, spectrograms_torch
    from trainer.sim.datasets import ProceduralDataset
    from trainer.sim.families import get_family
    from trainer.sim.observations import audio_fft_size

    torch.set_num_threads(1)
    ds = ProceduralDataset(get_family("replica-like"))
    scene_id = ds.scene_ids("train")[0]
    model, positions = ds.acoustics(scene_id), ds.scene(scene_id).graph.positions
    rng = np.random.default_rng(0)
    picks = [
        (positions[rng.integers(len(positions))], positions[rng.integers(len(positions))],
         int(rng.integers(4)))
        for _ in range(200)
    ]  # fmt: skip

    def rirs() -> None:
        for src, rcv, heading in picks:
            model.forget_recent()  # a first visit: no arrivals or tail kept from a call before
            model.rir(src, rcv, (heading,))

    parts = []
    for src, rcv, heading in picks:
        src, rcv = np.asarray(src, float)[:2], np.asarray(rcv, float)[:2]
        paths, rooms = model.paths(src, rcv)
        parts.append((src, rcv, heading, paths, rooms))
    per = 1e3 / len(picks)

    def each(fn) -> None:  # results dropped as they come: 200 held tails are 0.3 GB of faults
        for src, rcv, heading, paths, rooms in parts:
            fn(src, rcv, heading, paths, rooms)

    out = {
        "rir_ms": per * timed(rirs),
        "tail_ms": per * timed(lambda: each(lambda s, r, h, p, rm: model._tail(s, r, *rm, p))),
        "arrivals_ms": per
        * timed(lambda: each(lambda s, r, h, p, rm: model._render_paths(p, (h,)))),
    }

    n = audio_fft_size(ds.fs)
    sounds = ds.sounds.names("train", "unheard")
    clips = [full_spectrum(ds.sounds.spectrum(sounds[i % len(sounds)], n), n)
             for i in range(args.rows)]  # fmt: skip
    batch = np.concatenate(
        [model.rir(s, r, (h,)) for s, r, h in picks[: args.rows]]
    )  # (rows, 2, fs)
    numpy_specs = spectrograms(batch, clips, ds.fs)
    device_specs = spectrograms_torch(batch, clips, ds.fs, args.device)
    out["sound_numpy_ms"] = 1e3 / args.rows * timed(lambda: spectrograms(batch, clips, ds.fs))
    out["sound_torch_ms"] = (
        1e3 / args.rows * timed(lambda: spectrograms_torch(batch, clips, ds.fs, args.device))
    )
    out["torch_max_abs_diff_log1p"] = float(np.abs(numpy_specs - device_specs).max())
    result = {"machine": describe(), "device": args.device, "rows": args.rows, **out}
    for k, v in out.items():
        print(f"{k}: {v:.3g}")
    save(result, args.json)


if __name__ == "__main__":
    main()
