"""Tests for trainer.sim.sounds: the procedural sound classes, splits, wav folders, SoundBank."""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.fft
from scipy.io import wavfile
from scipy.signal import welch

from trainer.sim import sounds
from trainer.sim.sounds import (
    SOUND_NAMES,
    TELEPHONE,
    UNHEARD_SPLITS,
    SoundBank,
    load_wav_folder,
    render_sound,
    sound_names,
    telephone_ring,
)

FS = 16000
ALL = (TELEPHONE, *SOUND_NAMES)
REPO = Path(__file__).resolve().parents[1]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x, dtype=np.float64))))


def _window_rms(x: np.ndarray, fs: int, win: float = 0.05) -> np.ndarray:
    w = int(win * fs)
    frames = x[: x.size // w * w].astype(np.float64).reshape(-1, w)
    return np.sqrt(np.mean(frames * frames, axis=1))


@functools.cache
def _clip(name: str, fs: int, variant: int = 0) -> np.ndarray:
    """Rendered once per test process (tests of rendering itself call render_sound)."""
    return render_sound(name, fs, variant)


@pytest.fixture(params=[16000, 44100])
def clips(request: pytest.FixtureRequest) -> tuple[int, dict[str, np.ndarray]]:
    fs = request.param
    return fs, {name: _clip(name, fs) for name in ALL}


# --------------------------------------------------------------------------------------------
# Names and splits
# --------------------------------------------------------------------------------------------


def test_sound_names_are_102_unique_snake_case_without_telephone():
    assert len(SOUND_NAMES) == 102
    assert len(set(SOUND_NAMES)) == 102
    assert TELEPHONE == "telephone" and TELEPHONE not in SOUND_NAMES
    assert all(re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)*", n) for n in SOUND_NAMES)


def test_unheard_splits_are_73_11_18_disjoint_covering_and_ordered():
    assert {k: len(v) for k, v in UNHEARD_SPLITS.items()} == {"train": 73, "val": 11, "test": 18}
    parts = [set(v) for v in UNHEARD_SPLITS.values()]
    assert set.union(*parts) == set(SOUND_NAMES)
    assert sum(len(p) for p in parts) == 102  # disjoint
    order = {n: i for i, n in enumerate(SOUND_NAMES)}
    for names in UNHEARD_SPLITS.values():
        assert list(names) == sorted(names, key=order.__getitem__)


def test_the_original_split_follows_the_documented_fixed_seed_permutation():
    perm = np.random.default_rng(1020).permutation(102)
    cuts = {"train": perm[:73], "val": perm[73:84], "test": perm[84:]}
    for split, idx in cuts.items():
        assert sounds.ORIGINAL_SPLITS[split] == tuple(SOUND_NAMES[i] for i in sorted(idx))
        assert sound_names(split, "unheard-original") == sounds.ORIGINAL_SPLITS[split]


def test_unheard_split_is_drawn_within_families():
    """Every family gives each split its 73/11/18 share, rounded: within one of n * share."""
    from collections import Counter

    families = Counter(sounds.SOUND_FAMILIES)
    assert len(families) == 16 and families["impacts"] == 18
    for split, size in {"train": 73, "val": 11, "test": 18}.items():
        got = Counter(sounds.sound_family(n) for n in UNHEARD_SPLITS[split])
        for family, n in families.items():
            assert abs(got[family] - n * size / 102) < 1, (split, family, got[family], n)


def test_unheard_split_matches_in_spectrum_and_stationarity():
    """Two-sample KS tests of each statistic between every pair of splits: none can tell the
    splits apart (p > 0.5), while the original split's test sounds were lower (p < 0.05)."""
    from itertools import combinations

    from scipy.stats import ks_2samp

    from trainer.sim.sound_split import FEATURES, all_features, search

    features = all_features()

    def pvalues(split):
        return [
            ks_2samp([features[n][f] for n in split[a]], [features[n][f] for n in split[b]]).pvalue
            for f in FEATURES
            for a, b in combinations(("train", "val", "test"), 2)
        ]

    assert min(pvalues(UNHEARD_SPLITS)) > 0.5
    original = dict(zip(FEATURES, np.reshape(pvalues(sounds.ORIGINAL_SPLITS), (4, 3)), strict=True))
    assert original["energy_above_2k"][1] < 0.05 and original["centroid_hz"][1] < 0.05
    # The seed in use is the most balanced of the first 200.
    assert search(200)[0] == sounds.UNHEARD_SEED


# Run here and in a fresh interpreter, which loads sounds.py by path (no package imports).
_DIGEST = """
import hashlib


def digest(module):
    h = hashlib.sha256(repr(module.UNHEARD_SPLITS).encode())
    for name in ("telephone", "dog_bark", "noise_pink", "speech_male"):
        h.update(module.render_sound(name, 16000).tobytes())
    return h.hexdigest()
"""
_LOAD_BY_PATH = """
import importlib.util

spec = importlib.util.spec_from_file_location("s", "trainer/sim/sounds.py")
s = importlib.util.module_from_spec(spec)
spec.loader.exec_module(s)
"""


def test_splits_and_clips_are_the_same_in_a_fresh_process_with_another_hash_seed():
    namespace: dict = {}
    exec(_DIGEST, namespace)
    seed = "54321" if os.environ.get("PYTHONHASHSEED") == "12345" else "12345"
    out = subprocess.run(
        [sys.executable, "-c", _LOAD_BY_PATH + _DIGEST + "print(digest(s))"],
        cwd=REPO,
        env={**os.environ, "PYTHONHASHSEED": seed},
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == namespace["digest"](sounds)


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_sound_names_heard_and_unheard(split: str):
    assert sound_names(split, "heard") == (TELEPHONE,)
    assert sound_names(split, "unheard") == UNHEARD_SPLITS[split]


def test_sound_names_rejects_bad_split_and_sounds():
    with pytest.raises(ValueError, match=r"split.*train.*val.*test"):
        sound_names("validation", "heard")
    with pytest.raises(ValueError, match="sounds"):
        sound_names("train", "seen")


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def test_every_clip_is_1s_float32_at_rms_0_1_without_clipping(clips):
    fs, rendered = clips
    for name, x in rendered.items():
        assert x.shape == (fs,) and x.dtype == np.float32, name
        assert np.all(np.isfinite(x)), name
        assert abs(_rms(x) - 0.1) < 1e-3, name
        assert np.abs(x).max() < 1.0, name  # the limiter keeps peaks off the clip


@pytest.mark.parametrize("fs", [8000, 11025, 22050])
def test_other_sample_rates_render(fs: int):
    for name in ALL:
        x = render_sound(name, fs)
        assert x.shape == (fs,) and np.all(np.isfinite(x)), name
        assert abs(_rms(x) - 0.1) < 1e-3, name


def test_rendering_is_bit_identical(clips):
    fs, rendered = clips
    for name, x in rendered.items():
        assert render_sound(name, fs).tobytes() == x.tobytes(), name


def test_variants_are_different_instances():
    for name in ALL:
        assert np.abs(_clip(name, FS, 0) - _clip(name, FS, 1)).max() > 1e-3, name


def test_telephone_rings_continuously_with_its_peak_between_1_and_1_5_khz(clips):
    fs, rendered = clips
    x = rendered[TELEPHONE]
    assert np.array_equal(x, telephone_ring(fs))
    assert _window_rms(x, fs).min() > 0.3 * _rms(x)
    spectrum = np.abs(np.fft.rfft(x))
    peak = np.fft.rfftfreq(fs, 1.0 / fs)[np.argmax(spectrum)]
    assert 1000.0 <= peak <= 1500.0


def test_no_class_is_silent_for_more_than_40_percent_of_its_50ms_windows(clips):
    fs, rendered = clips
    for name, x in rendered.items():
        quiet = _window_rms(x, fs) < _rms(x) * 10.0 ** (-30.0 / 20.0)
        assert quiet.mean() <= 0.4, (name, quiet.mean())


def test_every_quarter_second_carries_sound(clips):
    # Sparse events must be spread over the whole second, not bunched.
    fs, rendered = clips
    for name, x in rendered.items():
        quarters = _window_rms(x, fs, 0.25)
        assert quarters.min() > _rms(x) * 10.0 ** (-25.0 / 20.0), name


@pytest.mark.parametrize("fs", [8000, 16000])
def test_no_energy_above_0_45_fs(fs: int):
    f = np.fft.rfftfreq(fs, 1.0 / fs)
    for name in ALL:
        power = np.abs(np.fft.rfft(_clip(name, fs).astype(np.float64))) ** 2
        assert power[f > 0.45 * fs].sum() < 1e-9 * power.sum(), name


@pytest.mark.parametrize("fs", [8000, 16000])
def test_harmonic_sources_do_not_alias(fs: int):
    # An aliased partial lands at k*fs - n*f0, off the harmonic grid of f0.
    f = np.fft.rfftfreq(fs, 1.0 / fs)
    for name, f0 in (("tone_saw_110", 110.0), ("hum_buzz_120", 120.0), ("tone_square_220", 220.0)):
        power = np.abs(np.fft.rfft(render_sound(name, fs).astype(np.float64))) ** 2
        off = np.abs(f / f0 - np.round(f / f0)) * f0 > 3.0  # > 3 Hz from any harmonic
        assert power[off].sum() < 1e-3 * power.sum(), name


def _octave_levels(x: np.ndarray, fs: int) -> np.ndarray:
    edges = np.array([125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 6000.0])
    f, p = welch(x.astype(np.float64), fs, nperseg=int(0.064 * fs))
    bands = np.array(
        [p[(f >= lo) & (f < hi)].sum() for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    )
    return 10.0 * np.log10(bands / bands.sum() + 1e-9)


def test_16khz_clips_have_no_energy_that_the_44khz_render_lacks():
    # A class at 16 kHz is the same sound as at 44.1 kHz, band-limited. Aliasing would put
    # substantial energy into an octave where the 44.1 kHz render (no aliasing below 6 kHz) has
    # next to none.
    for name in ALL:
        lo = _octave_levels(_clip(name, 16000), 16000)
        hi = _octave_levels(_clip(name, 44100), 44100)
        assert not np.any((lo > -25.0) & (hi < -40.0)), (name, lo.round(1), hi.round(1))


def test_render_sound_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"name 'not_a_sound'.*telephone.*tone_sine_440"):
        render_sound("not_a_sound", FS)
    for fs in (7999, 16000.0, True, "16000"):
        with pytest.raises(ValueError, match="fs"):
            render_sound("noise_pink", fs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fs"):
        telephone_ring(4000)
    with pytest.raises(ValueError, match="variant"):
        render_sound("noise_pink", FS, -1)


# --------------------------------------------------------------------------------------------
# Distinctness: nearest-centroid classification of held-out variants
# --------------------------------------------------------------------------------------------

_BAND_EDGES = np.geomspace(40.0, 0.45 * FS, 25)  # 24 log-spaced bands


def _features(x: np.ndarray) -> np.ndarray:
    """Spectral shape (24 log band energies) plus envelope statistics and modulation spectrum."""
    x = x.astype(np.float64)
    f, p = welch(x, FS, nperseg=2048)
    bands = np.array(
        [
            p[(f >= lo) & (f < hi)].sum()
            for lo, hi in zip(_BAND_EDGES[:-1], _BAND_EDGES[1:], strict=True)
        ]
    )
    spectral = 10.0 * np.log10(bands / bands.sum() + 1e-6)
    env = _window_rms(x, FS, 0.01)  # 100 frames
    env_db = 20.0 * np.log10(env / _rms(x) + 1e-3)
    mod = np.abs(np.fft.rfft(env / env.mean() - 1.0)) ** 2  # 1 Hz bins
    mod_bands = [
        10.0 * np.log10(mod[a:b].sum() / env.size + 1e-6)
        for a, b in ((1, 3), (3, 6), (6, 12), (12, 25), (25, 50))
    ]
    return np.r_[spectral, env_db.mean(), env_db.std(), mod_bands]


def test_classes_are_distinguishable_by_nearest_centroid():
    train = np.array([[_features(_clip(n, FS, v)) for v in (1, 2, 3)] for n in SOUND_NAMES])
    test = np.array([_features(_clip(n, FS, 4)) for n in SOUND_NAMES])
    flat = train.reshape(-1, train.shape[-1])
    mean, std = flat.mean(axis=0), flat.std(axis=0) + 1e-9  # z-score every feature
    centroids = ((train - mean) / std).mean(axis=1)
    z = (test - mean) / std
    guess = np.argmin(((z[:, None, :] - centroids[None]) ** 2).sum(-1), axis=1)
    accuracy = float(np.mean(guess == np.arange(len(SOUND_NAMES))))
    confused = [(SOUND_NAMES[i], SOUND_NAMES[g]) for i, g in enumerate(guess) if g != i]
    assert accuracy >= 0.85, confused


# --------------------------------------------------------------------------------------------
# Wav folders
# --------------------------------------------------------------------------------------------


def _tone(fs: int, seconds: float, f: float = 440.0) -> np.ndarray:
    return np.sin(2.0 * np.pi * f * np.arange(int(fs * seconds)) / fs)


def test_load_wav_folder_mixes_resamples_and_pads(tmp_path: Path):
    left = _tone(22050, 0.5)
    stereo = np.stack([left, np.zeros_like(left)], axis=1)
    wavfile.write(tmp_path / "b_stereo.wav", 22050, (0.5 * stereo * 32767).astype(np.int16))
    mono = 0.25 * _tone(16000, 1.5, 1000.0)
    wavfile.write(tmp_path / "a_float.wav", 16000, mono.astype(np.float32))
    wavfile.write(tmp_path / "c_u8.wav", 8000, (128 + 64 * _tone(8000, 1.0)).astype(np.uint8))
    (tmp_path / "notes.txt").write_text("not a wav")

    clips = load_wav_folder(tmp_path, 16000)
    assert list(clips) == ["a_float.wav", "b_stereo.wav", "c_u8.wav"]
    for x in clips.values():
        assert x.shape == (16000,) and x.dtype == np.float32
    np.testing.assert_allclose(clips["a_float.wav"], mono[:16000], atol=1e-6)  # trimmed
    stereo_clip = clips["b_stereo.wav"]
    assert abs(np.abs(stereo_clip[1000:7000]).max() - 0.25) < 0.01  # int16 scaled, channels mixed
    assert np.all(stereo_clip[8200:] == 0.0)  # 0.5 s of audio, then zero padding
    spectrum = np.abs(np.fft.rfft(stereo_clip))
    assert abs(np.argmax(spectrum) - 440) <= 1  # resampled, not just relabelled
    assert abs(np.abs(clips["c_u8.wav"]).max() - 0.5) < 0.02  # uint8 centred on 128


def test_load_wav_folder_errors_name_the_folder_or_file(tmp_path: Path):
    missing = tmp_path / "nope"
    with pytest.raises(ValueError, match=r"sound_folder .*nope.* does not exist"):
        load_wav_folder(missing, FS)
    (tmp_path / "file.wav").write_bytes(b"")
    with pytest.raises(ValueError, match="does not exist"):
        load_wav_folder(tmp_path / "file.wav", FS)  # a file, not a directory

    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no sounds here")
    with pytest.raises(ValueError, match=r"sound_folder .*empty.* contains no \.wav files"):
        load_wav_folder(empty, FS)

    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "broken.wav").write_bytes(b"this is definitely not RIFF audio" * 10)
    with pytest.raises(ValueError, match=r"cannot read wav file .*broken\.wav"):
        load_wav_folder(corrupt, FS)

    silent = tmp_path / "silent"
    silent.mkdir()
    wavfile.write(silent / "zeros.wav", FS, np.zeros(FS, dtype=np.int16))
    with pytest.raises(ValueError, match=r"zeros\.wav"):
        load_wav_folder(silent, FS)

    with pytest.raises(ValueError, match="fs"):
        load_wav_folder(silent, 100)


# --------------------------------------------------------------------------------------------
# SoundBank
# --------------------------------------------------------------------------------------------


def test_sound_bank_caches_read_only_clips_and_spectra():
    bank = SoundBank(FS)
    clip = bank.get("dog_bark")
    assert bank.get("dog_bark") is clip
    np.testing.assert_array_equal(clip, render_sound("dog_bark", FS))
    with pytest.raises(ValueError):
        clip[0] = 1.0  # read-only

    spec = bank.spectrum("dog_bark", 2 * FS)
    assert bank.spectrum("dog_bark", 2 * FS) is spec
    np.testing.assert_allclose(spec, scipy.fft.rfft(clip, 2 * FS))
    assert not spec.flags.writeable
    assert bank.spectrum("dog_bark", FS).shape == (FS // 2 + 1,)

    assert bank.names("val", "unheard") == UNHEARD_SPLITS["val"]
    assert bank.names("test", "heard") == (TELEPHONE,)
    with pytest.raises(ValueError, match="name"):
        bank.get("unicorn")
    with pytest.raises(ValueError, match="split"):
        bank.names("dev", "heard")


def _write_folder(folder: Path, names: list[str]) -> None:
    folder.mkdir()
    for i, name in enumerate(names):
        wavfile.write(folder / name, 8000, (1000 * _tone(8000, 0.1, 200.0 + i)).astype(np.int16))


def test_sound_bank_from_folder_splits_its_files(tmp_path: Path):
    files = ["telephone.wav"] + [f"s{i:02d}.wav" for i in range(9)]
    _write_folder(tmp_path / "ten", files)
    bank = SoundBank(FS, tmp_path / "ten")
    assert bank.names("train", "heard") == ("telephone",)
    parts = {split: bank.names(split, "unheard") for split in ("train", "val", "test")}
    assert {k: len(v) for k, v in parts.items()} == {"train": 7, "val": 1, "test": 2}
    assert sorted(sum(parts.values(), ())) == sorted(f[:-4] for f in files)
    clip = bank.get("s03")
    assert clip.shape == (FS,) and not clip.flags.writeable and bank.get("s03") is clip

    _write_folder(tmp_path / "full", [f"x{i:03d}.wav" for i in range(102)])
    full = SoundBank(FS, tmp_path / "full")
    sizes = {s: len(full.names(s, "unheard")) for s in ("train", "val", "test")}
    assert sizes == {"train": 73, "val": 11, "test": 18}
    with pytest.raises(ValueError, match=r"telephone"):
        full.names("train", "heard")

    _write_folder(tmp_path / "two", ["a.wav", "b.wav"])
    with pytest.raises(ValueError, match=r"too few \.wav files"):
        SoundBank(FS, tmp_path / "two").names("val", "unheard")
