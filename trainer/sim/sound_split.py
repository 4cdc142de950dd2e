"""Choosing the unheard split: sound statistics, the balance test and the seed search.

SoundSpaces splits its 102 sounds at random 73/11/18, so train, val and test sounds come from
the same population of kinds of sound. A single draw can still be unlucky (this simulator's
first split put pure tones, mains hum and brown noise in test: median energy share above 2 kHz
0.01 against 0.15 in train). Here the split is drawn within each family (``sounds.
stratified_split``) and, among seeds 0..N-1, the one whose splits differ least is kept: the
largest smallest p-value of two-sample Kolmogorov-Smirnov tests of four statistics between
every pair of splits (a re-randomisation design: the draw is random, the seed is chosen for
balance, never for any agent's score).

Statistics of each 1 s clip at 44.1 kHz: spectral centroid and bandwidth (Hz, power-weighted
mean and standard deviation of frequency), the share of energy above 2 kHz, and stationarity
(coefficient of variation of the RMS over 20 ms frames: 0 for a steady hum, large for ticks).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations

import numpy as np

from .sounds import (
    ORIGINAL_SPLITS,
    SOUND_FAMILIES,
    SOUND_NAMES,
    UNHEARD_SPLITS,
    render_sound,
    stratified_split,
)

FS = 44100
FEATURES = ("centroid_hz", "bandwidth_hz", "energy_above_2k", "stationarity_cv")
FRAME_S = 0.02


def clip_features(clip: np.ndarray, fs: int = FS) -> dict[str, float]:
    x = np.asarray(clip, dtype=np.float64)
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1.0 / fs)
    total = power.sum()
    centroid = float((f * power).sum() / total)
    bandwidth = float(np.sqrt(((f - centroid) ** 2 * power).sum() / total))
    frame = int(FRAME_S * fs)
    rms = np.sqrt((x[: x.size // frame * frame].reshape(-1, frame) ** 2).mean(axis=1))
    return {
        "centroid_hz": centroid,
        "bandwidth_hz": bandwidth,
        "energy_above_2k": float(power[f > 2000].sum() / total),
        "stationarity_cv": float(rms.std() / rms.mean()),
    }


@lru_cache(maxsize=1)
def all_features() -> dict[str, dict[str, float]]:
    """The statistics of every procedural class (renders the 102 clips once, a few seconds)."""
    return {name: clip_features(render_sound(name, FS)) for name in SOUND_NAMES}


def balance(split: dict[str, tuple[str, ...]]) -> dict[tuple[str, str, str], float]:
    """KS p-value per (feature, split a, split b)."""
    from scipy import stats  # here: importing it costs ~1 s, and few processes balance splits

    features = all_features()
    out = {}
    for feature in FEATURES:
        for a, b in combinations(split, 2):
            xa = [features[n][feature] for n in split[a]]
            xb = [features[n][feature] for n in split[b]]
            out[(feature, a, b)] = float(stats.ks_2samp(xa, xb).pvalue)
    return out


def search(seeds: int = 1000) -> tuple[int, float]:
    """The seed in 0..seeds-1 whose stratified split has the largest smallest KS p-value."""
    best = (-1, -1.0)
    for seed in range(seeds):
        worst = min(balance(stratified_split(SOUND_NAMES, SOUND_FAMILIES, seed)).values())
        if worst > best[1]:
            best = (seed, worst)
    return best


def table() -> str:
    """Markdown: per split the median [IQR] of each statistic, and the KS p-values, for the
    split in use ("unheard") and the first one ("unheard-original")."""
    features = all_features()
    lines = []
    for label, split in (("unheard", UNHEARD_SPLITS), ("unheard-original", ORIGINAL_SPLITS)):
        lines += [
            f"`{label}`:",
            "",
            "| statistic | train (73) | val (11) | test (18) | KS p train-val | train-test "
            "| val-test |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        p = balance(split)
        for feature in FEATURES:
            cells = []
            for part in ("train", "val", "test"):
                v = np.array([features[n][feature] for n in split[part]])
                q1, med, q3 = np.percentile(v, [25, 50, 75])
                digits = 0 if feature.endswith("hz") else 2
                cells.append(f"{med:.{digits}f} [{q1:.{digits}f}, {q3:.{digits}f}]")
            tests = [p[(feature, a, b)] for a, b in (("train", "val"), ("train", "test"),
                                                      ("val", "test"))]  # fmt: skip
            lines.append(
                f"| {feature} | " + " | ".join(cells) + " | "
                + " | ".join(f"{t:.2f}" for t in tests) + " |"
            )  # fmt: skip
        lines.append("")
    return "\n".join(lines)
