"""Procedural 1-second source sounds for the SoundSpaces-style AudioGoal task.

The agent hears a 1 s source clip convolved with binaural room impulse responses and has to walk
to the source. SoundSpaces ships 102 recorded clips (``sounds/1s_all/*.wav``); this module makes
102 procedural stand-ins plus the "heard" telephone, and can load a user's wav folder instead.

Every clip is exactly ``fs`` samples of float32, band-limited below 0.45 * fs, normalised to an
RMS of 0.1 and deterministic: the random generators are seeded from ``crc32(f"{name}:{variant}")``
(Python's ``hash`` is salted per process, so it would not reproduce). Variant 0 is the clip the
simulator uses; other variants jitter pitch, rate, timing and noise seed to give further
instances of the same class (used to test that the classes are distinguishable).

Because an agent hears the same 1 s window at every step, every clip carries sound across the
whole second: sparse events are spread over the second on a jittered grid, and sparse classes get
room reverberation and a recording noise floor (about -24 dB), as real recordings have.
"""

from __future__ import annotations

import functools
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.fft
from scipy.io import wavfile
from scipy.signal import resample_poly, sosfilt

TELEPHONE = "telephone"
TARGET_RMS = 0.1
MIN_FS = 8000
BAND_LIMIT = 0.45  # fraction of fs: all content stays below this, so nothing aliases
MAX_CREST = 5.0  # peak / RMS limit (14 dB): with band-limiting, peaks measured <= 0.86 at RMS 0.1
SPLIT_SEED = 1020
# SoundSpaces splits its 102 sounds 73/11/18. The CRFN paper reports 78/11/18, which sums to 107,
# not 102, so it is taken to be a typo and the SoundSpaces sizes are used.
SPLIT_SIZES = {"train": 73, "val": 11, "test": 18}
SPLITS = tuple(SPLIT_SIZES)
# "unheard": the 102 classes split 73/11/18 by a draw stratified by family whose splits match in
# spectral centroid, bandwidth, energy above 2 kHz and stationarity (sound_split.py chose the
# seed; docs/SIMULATOR.md has the table). "unheard-original": the first split (a plain seeded
# permutation, SPLIT_SEED), whose test sounds happened to be mostly low-frequency; kept for
# comparison with results measured on it.
UNHEARD_SEED = 199  # `avnav sim sound-split --search`: smallest KS p 0.73 over 1,000 seeds
SOUND_SETS = ("heard", "unheard", "unheard-original")

Partials = tuple[tuple[float, float], ...]
Am = tuple[float, float, str]


# --------------------------------------------------------------------------------------------
# Rendering context and shared primitives
# --------------------------------------------------------------------------------------------


class _Ctx:
    """What every generator needs: the sample rate, the variant and two seeded generators.

    ``rng`` draws parameters (event times, pitches, phases) and ``noise`` draws sample streams.
    Noise needs fs-dependent numbers of draws; keeping it apart makes every parameter the same
    at every fs, so a class at 16 kHz is the 44.1 kHz sound band-limited, not another sound."""

    def __init__(self, fs: int, seed: int, variant: int) -> None:
        self.fs = fs
        self.n = fs  # exactly 1 s
        self.rng, self.noise = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
        )
        self.variant = variant
        self.t = np.arange(fs) / fs
        self.top = BAND_LIMIT * fs

    def jit(self, x: float, rel: float = 0.03) -> float:
        """``x`` for variant 0, else ``x`` jittered by up to +-``rel`` (another instance)."""
        if self.variant == 0:
            return x
        return x * (1.0 + rel * self.rng.uniform(-1.0, 1.0))

    def cap(self, f: float) -> float:
        """Lowers a carrier that would not fit below the band limit (all carriers are <= 6 kHz,
        so this changes nothing at fs >= 16 kHz)."""
        return min(f, 0.38 * self.fs)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x, dtype=np.float64))))


def _db(db: float) -> float:
    return 10.0 ** (db / 20.0)


def _scaled(x: np.ndarray, ref: np.ndarray, db: float) -> np.ndarray:
    """``x`` scaled to ``db`` relative to the RMS of ``ref``."""
    return x * (_rms(ref) / _rms(x) * _db(db))


def _sin(cycles: np.ndarray) -> np.ndarray:
    """sin(2 pi cycles). Wrapped first, then float32: numpy's float32 sin is SIMD and about 7x
    faster than float64 here, and 1e-7 of phase error is far below audibility."""
    return np.sin((2.0 * np.pi * (cycles - np.floor(cycles))).astype(np.float32))


def _decay(t: np.ndarray, tau: float) -> np.ndarray:
    return np.exp((-t / tau).astype(np.float32))


def _harm(n: int, tilt_db: float = -6.0, odd: bool = False) -> Partials:
    """Harmonic partials 1..n (odd ones only if ``odd``) falling by ``tilt_db`` per octave."""
    ks = range(1, 2 * n, 2) if odd else range(1, n + 1)
    return tuple((float(k), _db(tilt_db * float(np.log2(k)))) for k in ks)


def _partials(
    cycles: np.ndarray, partials: Partials, fmax: float, top: float, phases: np.ndarray
) -> np.ndarray:
    """Sum of amp * sin(2 pi (ratio * cycles + phase)) over the partials below ``top`` Hz
    (``fmax`` is the fundamental's peak frequency), so nothing aliases.

    With three or more partials, integer ratios use the recurrence z**k = z**(k-1) * z on
    complex64: one complex multiply per harmonic instead of one sine, so 100-harmonic sources
    are cheap."""
    out = np.zeros(cycles.size)
    coef: dict[int, complex] = {}
    for (ratio, amp), ph in zip(partials, phases, strict=True):
        if ratio * fmax >= top:
            continue
        if float(ratio).is_integer() and len(partials) >= 3:
            k = int(ratio)
            coef[k] = coef.get(k, 0.0) + amp * np.exp(2j * np.pi * ph)
        else:
            out += amp * _sin(ratio * cycles + ph)
    if coef:
        frac = (2.0 * np.pi * (cycles - np.floor(cycles))).astype(np.float32)
        z1 = np.cos(frac) + 1j * np.sin(frac)
        zk = np.ones_like(z1)
        for k in range(1, max(coef) + 1):
            zk *= z1
            if k in coef:
                out += (zk * np.complex64(coef[k])).imag
    return out


def _osc(c: _Ctx, freq: float | np.ndarray, partials: Partials) -> np.ndarray:
    """Phase-continuous additive oscillator on a constant or time-varying fundamental."""
    if np.ndim(freq) == 0:
        cycles, fmax = float(freq) * c.t, float(freq)
    else:
        cycles, fmax = np.cumsum(freq) / c.fs, float(np.max(freq))
    # Phases are drawn for every partial, so the rest of the random stream is the same at any fs.
    return _partials(cycles, partials, fmax, c.top, c.rng.uniform(0.0, 1.0, len(partials)))


def _white(c: _Ctx, n: int) -> np.ndarray:
    """Uniform white noise (3x cheaper than Gaussian; spectral shaping makes it Gaussian)."""
    return c.noise.random(n) - 0.5


def _spectrum_noise(
    c: _Ctx, gain: Callable[[np.ndarray], np.ndarray], n: int | None = None
) -> np.ndarray:
    """Noise of length ``n`` shaped in the frequency domain by ``gain(f_hz)``."""
    n = c.n if n is None else n
    spec = scipy.fft.rfft(_white(c, n))
    return scipy.fft.irfft(spec * gain(scipy.fft.rfftfreq(n, 1.0 / c.fs)), n)


def _tilt(alpha: float) -> Callable[[np.ndarray], np.ndarray]:
    """Power spectrum ~ f**-alpha (0 white, 1 pink, 2 brown, -1 blue)."""
    return lambda f: np.maximum(f, 20.0) ** (-alpha / 2.0)


def _band(fc: float, width_oct: float) -> Callable[[np.ndarray], np.ndarray]:
    """Gaussian band on a log-frequency axis, ``width_oct`` octaves standard deviation."""
    return lambda f: np.exp(-0.5 * (np.log2(np.maximum(f, 1.0) / fc) / width_oct) ** 2)


def _lfo(c: _Ctx, rate: float) -> np.ndarray:
    """Smooth random modulation in [-1, 1] with content below ``rate`` Hz."""
    x = _spectrum_noise(c, lambda f: ((f > 0) & (f < rate)).astype(float))
    return x / max(float(np.abs(x).max()), 1e-12)


def _am(c: _Ctx, am: Am | None) -> np.ndarray | float:
    """Amplitude modulation (rate Hz, depth 0..1, 'sine' | 'random'); 1.0 when ``am`` is None."""
    if am is None:
        return 1.0
    rate, depth, kind = am
    rate = c.jit(rate, 0.05)
    if kind == "sine":
        mod = _sin(rate * c.t + c.rng.uniform(0.0, 1.0))
    else:
        mod = _lfo(c, rate)
    return 1.0 + depth * mod


def _formant_sos(c: _Ctx, formants: Iterable[float], bw: float = 90.0) -> np.ndarray:
    """Second-order sections of a cascade of two-pole formant resonators (bandwidths widen with
    frequency, as in speech); formants near the band limit are left out."""
    sections = [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]  # identity, for when every formant is left out
    for k, f in enumerate(formants):
        if f < 0.9 * c.top:
            r = np.exp(-np.pi * bw * (1.0 + 0.5 * k) / c.fs)
            cos = np.cos(2.0 * np.pi * f / c.fs)
            sections.append([1.0 - r, 0.0, 0.0, 1.0, -2.0 * r * cos, r * r])
    return np.array(sections)


def _onsets(c: _Ctx, rate: float, jitter: float = 0.25, poisson: bool = False) -> np.ndarray:
    """Event times in [0, 1). Regular events: round(rate) of them on a jittered grid around the
    circle of the looping clip, so they are spread over the whole second. Dense textures
    (``poisson``): a Poisson number of uniformly random times."""
    if poisson:
        count = max(1, int(c.rng.poisson(c.jit(rate, 0.06))))
        return np.sort(c.rng.uniform(0.0, 1.0, count))
    k = max(1, round(rate))
    slots = np.arange(k) + c.rng.uniform(0.0, 1.0) + jitter * c.rng.uniform(-0.5, 0.5, k)
    return np.sort((slots / k) % 1.0)


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Circular moving average over ``width`` samples (cumulative sums: O(n) for any width)."""
    width = max(1, width)
    cs = np.cumsum(np.pad(x, (width // 2 + 1, width - width // 2 - 1), mode="wrap"))
    return (cs[width:] - cs[:-width]) / width


def _train(c: _Ctx, times: np.ndarray, amps: np.ndarray | float = 1.0) -> np.ndarray:
    x = np.zeros(c.n)
    np.add.at(x, (np.asarray(times) * c.fs).astype(int) % c.n, amps)
    return x


def _cconv(x: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Circular convolution: tails wrap to the start, so the clip loops seamlessly."""
    n = x.size
    return scipy.fft.irfft(scipy.fft.rfft(x) * scipy.fft.rfft(kernel[:n], n), n)


def _scatter(c: _Ctx, times: Iterable[float], segments: Iterable[np.ndarray]) -> np.ndarray:
    """Adds each segment at its time, wrapping around the end of the second."""
    out = np.zeros(c.n)
    for t0, seg in zip(times, segments, strict=True):
        seg = seg[: c.n]
        i = int(t0 * c.fs) % c.n
        end = i + seg.size
        out[i : min(end, c.n)] += seg[: c.n - i]
        if end > c.n:
            out[: end - c.n] += seg[c.n - i :]
    return out


def _seg_t(c: _Ctx, dur: float) -> np.ndarray:
    return np.arange(max(2, int(min(dur, 1.0) * c.fs))) / c.fs


def _ringer(
    c: _Ctx, tau: float, partials: Partials, decay_exp: float = 0.5, dur: float = 0.0
) -> Callable[[float], np.ndarray]:
    """Struck-mode kernels of ``dur`` s (default 5 tau, -43 dB) as a function of pitch: decaying
    partials, higher ones faster (tau / ratio**decay_exp), with a 0.5 ms attack. The envelopes
    are computed once and shared by every strike."""
    t = _seg_t(c, dur or 5.0 * tau)
    attack = 1.0 - _decay(t, 0.0005)
    envs = [(r, a * attack * _decay(t, tau / r**decay_exp)) for r, a in partials]

    def ring(f0: float) -> np.ndarray:
        out = np.zeros(t.size)
        for ratio, env in envs:
            if ratio * f0 < c.top:
                out += env * _sin(ratio * f0 * t)
        return out

    return ring


def _burst(c: _Ctx, fc: float, width_oct: float, tau: float) -> np.ndarray:
    """Decaying band-noise kernel (a click, a clap, a scuff)."""
    t = _seg_t(c, 5.0 * tau)
    return _spectrum_noise(c, _band(c.cap(fc), width_oct), t.size) * _decay(t, tau)


def _room(c: _Ctx, x: np.ndarray, rt60: float, wet: float) -> np.ndarray:
    """Diffuse reverberation (exponentially decaying noise impulse response)."""
    t = _seg_t(c, rt60)
    ir = _white(c, t.size) * _decay(t, rt60 / 6.91)  # 60 dB down after rt60
    return x + wet * _cconv(x, ir / np.sqrt(np.sum(ir * ir)))


def _floor(c: _Ctx, x: np.ndarray, db: float | None, alpha: float = 1.0) -> np.ndarray:
    """Adds a recording noise floor ``db`` below the signal's RMS (None: no floor)."""
    if db is None:
        return x
    return x + _scaled(_spectrum_noise(c, _tilt(alpha)), x, db)


def _limit(x: np.ndarray, fs: int) -> np.ndarray:
    """Peak limiter: holds peaks to MAX_CREST x RMS with a gain that varies smoothly over
    milliseconds (so it adds no distortion products). Clicks and ticks have crest factors up to
    25 dB and would clip at RMS 0.1; limiting lowers the RMS too, so it is applied three times
    (measured: enough for every class)."""
    block = max(1, fs // 1000)  # 1 ms
    centres = (np.arange(-(-x.size // block)) + 0.5) * block
    for _ in range(3):
        thr = MAX_CREST * _rms(x)
        if np.abs(x).max() <= thr:
            break
        env = np.abs(np.pad(x, (0, -x.size % block))).reshape(-1, block).max(axis=1)
        env = np.maximum(env, np.maximum(np.roll(env, 1), np.roll(env, -1)))  # look-ahead
        gain = np.minimum(1.0, thr / np.maximum(env, 1e-12))
        smooth = np.convolve(np.pad(gain, 2, mode="wrap"), np.ones(5) / 5.0, "valid")
        x = x * np.interp(np.arange(x.size), centres, np.minimum(gain, smooth), period=x.size)
    return x


@functools.lru_cache(maxsize=8)
def _band_mask(fs: int) -> np.ndarray:
    """rfft gains for 20 Hz .. 0.45 fs with raised-cosine edges (10..30 Hz: below 20 Hz is
    inaudible DC drift; 0.43..0.45 fs at the top)."""
    f = scipy.fft.rfftfreq(fs, 1.0 / fs)
    lo = np.clip((f - 10.0) / 20.0, 0.0, 1.0)
    hi = np.clip((BAND_LIMIT * fs - f) / (0.02 * fs), 0.0, 1.0)
    mask = (0.5 - 0.5 * np.cos(np.pi * lo)) * (0.5 - 0.5 * np.cos(np.pi * hi))
    mask.flags.writeable = False
    return mask


def _finish(x: np.ndarray, fs: int) -> np.ndarray:
    """Limits peaks, band-limits, normalises to TARGET_RMS, clips to [-1, 1], casts to float32."""
    y = scipy.fft.irfft(scipy.fft.rfft(_limit(x, fs)) * _band_mask(fs), x.size)
    y *= TARGET_RMS / _rms(y)
    return np.clip(y, -1.0, 1.0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Generators, by family. Each returns an un-normalised float64 array of c.n samples.
# --------------------------------------------------------------------------------------------


# Harmonic tones and hums --------------------------------------------------------------------
def _g_tone(
    c: _Ctx,
    f0: float,
    partials: Partials,
    vibrato: float = 0.0,
    breath_db: float | None = None,
    am: Am | None = None,
) -> np.ndarray:
    f0 = c.jit(f0)
    freq = f0 * (1.0 + vibrato * _sin(c.jit(5.5, 0.1) * c.t)) if vibrato else f0
    x = _osc(c, freq, partials) * _am(c, am)
    if breath_db is not None:  # a flute's breath noise sits around its second harmonic
        x += _scaled(_spectrum_noise(c, _band(c.cap(2.0 * f0), 0.6)), x, breath_db)
    return x


def _g_hum(
    c: _Ctx, f0: float, partials: Partials, beat: float = 0.0, floor_db: float = -30.0
) -> np.ndarray:
    f0 = c.jit(f0, 0.01)  # mains hums drift by well under 1 %
    x = _osc(c, f0, partials)
    if beat:  # a slightly detuned second source beats against the first
        x += 0.8 * _osc(c, f0 + c.jit(beat, 0.1), partials)
    return _floor(c, x, floor_db)


# Sirens and chirps --------------------------------------------------------------------------
_SWEEP_SHAPES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sine": lambda p: 0.5 - 0.5 * np.cos(2.0 * np.pi * p),
    "tri": lambda p: 1.0 - np.abs(2.0 * p - 1.0),
    "square": lambda p: (p < 0.5).astype(float),
    "up": lambda p: p,
    "down": lambda p: 1.0 - p,
}


def _g_siren(
    c: _Ctx, f_lo: float, f_hi: float, rate: float, shape: str, partials: Partials
) -> np.ndarray:
    f_lo, f_hi, rate = c.jit(f_lo), c.jit(f_hi), c.jit(rate, 0.05)
    p = (rate * c.t + c.rng.uniform(0.0, 1.0)) % 1.0
    freq = f_lo * (f_hi / f_lo) ** _SWEEP_SHAPES[shape](p)  # exponential: even in pitch
    return _osc(c, freq, partials)


# Noise, wind ---------------------------------------------------------------------------------
def _g_colour(c: _Ctx, alpha: float) -> np.ndarray:
    return _spectrum_noise(c, _tilt(alpha))


def _g_band(c: _Ctx, fc: float, width: float, am: Am | None = None) -> np.ndarray:
    return _spectrum_noise(c, _band(c.cap(c.jit(fc)), width)) * _am(c, am)


def _g_wind(
    c: _Ctx, fc: float, width: float, gust: float, depth: float, whistle_db: float | None = None
) -> np.ndarray:
    env = 1.0 + depth * _lfo(c, c.jit(gust, 0.1))
    x = _spectrum_noise(c, _band(c.jit(fc), width)) * env
    if whistle_db is not None:  # an edge tone that wanders in pitch with the gusts
        whistle = _osc(c, 2.0 * fc * (1.0 + 0.08 * _lfo(c, gust)), ((1.0, 1.0),)) * env**2
        x += _scaled(whistle, x, whistle_db)
    return x


# Mixtures (fans, appliances, rain, alarms over an engine) ------------------------------------
Part = tuple[float, Callable[..., np.ndarray], dict[str, Any]]


def _g_mix(c: _Ctx, parts: tuple[Part, ...]) -> np.ndarray:
    """Sum of other generators, each at ``db`` relative to unit RMS."""
    out = np.zeros(c.n)
    for db, gen, params in parts:
        x = gen(c, **params)
        out += x * (_db(db) / _rms(x))
    return out


# Impacts: ticks, knocks, footsteps, typing, claps ---------------------------------------------
_BODY: Partials = ((1.0, 1.0), (1.71, 0.5), (2.93, 0.3))  # a plate-like body: inharmonic modes


def _g_impacts(
    c: _Ctx,
    rate: float,
    fc: float,
    tau: float,
    ring_db: float | None = 0.0,
    partials: Partials = _BODY,
    click_fc: float = 3000.0,
    click_width: float = 1.0,
    click_tau: float = 0.002,
    click_db: float | None = -6.0,
    sub: tuple[tuple[float, float, float], ...] = ((0.0, 1.0, 1.0),),
    poisson: bool = False,
    rt60: float = 0.3,
    wet: float = 0.2,
    floor_db: float | None = -24.0,
) -> np.ndarray:
    """Repeated impacts. Each event is a ring (body modes) plus a noise click; ``sub`` lists
    (offset s, amplitude, pitch ratio) sub-hits per event (tick-tock, heel-toe, press-release)."""
    times = _onsets(c, rate, poisson=poisson)
    fc = c.jit(fc)
    out = np.zeros(c.n)
    for offset, amp, ratio in sub:
        amps = amp * (1.0 + 0.2 * c.rng.uniform(-1.0, 1.0, times.size))
        kernel = np.zeros(1)
        if ring_db is not None:
            kernel = _ringer(c, tau, partials)(c.cap(fc * ratio)) * _db(ring_db)
        if click_db is not None:
            click = _burst(c, click_fc * ratio, click_width, click_tau)
            click *= _db(click_db) * np.sqrt(tau / click_tau)  # same energy as the ring at 0 dB
            size = max(kernel.size, click.size)
            kernel = np.pad(kernel, (0, size - kernel.size)) + np.pad(click, (0, size - click.size))
        out += _cconv(_train(c, times + offset, amps), kernel)
    return _floor(c, _room(c, out, rt60, wet), floor_db)


# Struck resonators: bells, glass, the telephone ----------------------------------------------
def _g_struck(
    c: _Ctx,
    f0: float,
    ratios: Partials,
    tau: float,
    rate: float,
    pitches: tuple[float, ...] = (1.0,),
    poisson: bool = False,
    spread: float = 1.0,
    decay_exp: float = 0.5,
    rt60: float = 0.5,
    wet: float = 0.15,
    floor_db: float | None = -30.0,
) -> np.ndarray:
    """Struck inharmonic resonators. Each strike picks a pitch from ``pitches`` (random order),
    times a random factor up to ``spread`` (for shards of glass)."""
    f0 = c.jit(f0)
    times = _onsets(c, rate, poisson=poisson)
    picks = c.rng.choice(np.asarray(pitches), times.size)
    factors = spread ** c.rng.uniform(0.0, 1.0, times.size)
    amps = 1.0 + 0.3 * c.rng.uniform(-1.0, 1.0, times.size)
    ring = _ringer(c, tau, ratios, decay_exp)
    segments = (a * ring(c.cap(f0 * p * s)) for p, s, a in zip(picks, factors, amps, strict=True))
    return _floor(c, _room(c, _scatter(c, times, segments), rt60, wet), floor_db)


def _g_telephone(c: _Ctx) -> np.ndarray:
    """Electromechanical bell: a hammer alternates between two gongs 40 times per second.

    Each gong (1150 and 1320 Hz) has inharmonic modes decaying with tau = 90 ms, longer than the
    25 ms between strikes, so the ringing never stops. The clip is a steady-state window of the
    2 s ring burst (North American cadence), so all of it rings."""
    gong: Partials = ((1.0, 1.0), (2.32, 0.45), (3.87, 0.25), (5.45, 0.12))
    strike = 1.0 / c.jit(40.0, 0.03)
    ring = _ringer(c, 0.09, gong)
    out = np.zeros(c.n)
    for k, f0 in enumerate((1150.0, 1320.0)):
        times = np.arange(k * strike, 1.0, 2.0 * strike)
        amps = 1.0 + 0.15 * c.rng.uniform(-1.0, 1.0, times.size)
        out += _cconv(_train(c, times, amps), ring(c.jit(f0, 0.01)))
    clatter = _cconv(_train(c, np.arange(0.0, 1.0, strike)), _burst(c, 3000.0, 1.0, 0.001))
    return out + _scaled(clatter, out, -10.0)


# Bubbles: drips, rain drops ------------------------------------------------------------------
def _g_drips(
    c: _Ctx,
    rate: float,
    f0: float,
    tau: float,
    spread: float = 1.3,
    chirp: float = 1.5,
    poisson: bool = False,
    rt60: float = 0.4,
    wet: float = 0.3,
    floor_db: float | None = -24.0,
) -> np.ndarray:
    """Drops: a Minnaert bubble rings at a pitch that rises as it nears the surface."""
    times = _onsets(c, rate, poisson=poisson)
    f0s = c.jit(f0) * spread ** c.rng.uniform(-1.0, 1.0, times.size)
    amps = 1.0 + 0.3 * c.rng.uniform(-1.0, 1.0, times.size)
    t = _seg_t(c, 5.0 * tau)
    env = (1.0 - _decay(t, 0.0005)) * _decay(t, tau)
    # cycles of a linear upward sweep f * (1 + chirp * t / (5 tau))
    sweep = t + chirp * t * t / (10.0 * tau)

    def drop(f: float, a: float) -> np.ndarray:
        f = c.cap(f)
        # Fade out where the rising pitch would reach the band limit, instead of aliasing.
        fit = np.clip((0.95 * c.top - f * (1.0 + chirp * t / (5.0 * tau))) / (0.05 * c.top), 0, 1)
        return a * env * fit * _sin(f * sweep)

    return _floor(c, _room(c, _scatter(c, times, map(drop, f0s, amps)), rt60, wet), floor_db)


# Beep patterns -------------------------------------------------------------------------------
def _morse(code: str) -> str:
    """On/off units for a morse string ('.', '-', ' ' between letters), with a word gap."""
    letters = ["0".join("1" if s == "." else "111" for s in letter) for letter in code.split()]
    return "000".join(letters) + "0000000"


def _g_beeps(
    c: _Ctx,
    pattern: str,
    unit: float,
    tones: tuple[tuple[float, ...], ...],
    partials: Partials = ((1.0, 1.0),),
    floor_db: float | None = -22.0,
) -> np.ndarray:
    """On/off ``pattern`` (one char per ``unit`` s), repeated from a random offset; successive
    beeps cycle through ``tones`` (chords, e.g. DTMF pairs)."""
    unit = c.jit(unit, 0.04)
    on = np.array([ch == "1" for ch in pattern])
    idx = (c.t / unit + c.rng.uniform(0.0, len(pattern))).astype(int)
    gate = on[idx % on.size].astype(float)
    beep = np.cumsum(np.diff(gate, prepend=0.0) > 0) % len(tones)  # which beep selects the tone
    pitch = c.jit(1.0, 0.02)
    out = np.zeros(c.n)
    for k, chord in enumerate(tones):
        own_gate = _smooth(gate * (beep == k), int(0.005 * c.fs))  # 5 ms ramps: no clicks
        for f in chord:
            out += _osc(c, c.cap(f * pitch), partials) * own_gate
    return _floor(c, out, floor_db)


# Formant "speech" ----------------------------------------------------------------------------
_VOWELS = {  # (F1, F2, F3) Hz, adult male (Peterson and Barney 1952)
    "a": (730.0, 1090.0, 2440.0),
    "e": (530.0, 1840.0, 2480.0),
    "i": (270.0, 2290.0, 3010.0),
    "o": (570.0, 840.0, 2410.0),
    "u": (300.0, 870.0, 2240.0),
    "ae": (660.0, 1720.0, 2410.0),
    "er": (490.0, 1350.0, 1690.0),
}


def _g_speech(
    c: _Ctx,
    f0: float,
    vowels: tuple[str, ...],
    syllable_rate: float,
    scale: float = 1.0,
    whisper: bool = False,
    intonation: float = 0.15,
) -> np.ndarray:
    """Vowel sequence: a glottal source (harmonics falling 12 dB/octave, or noise for a whisper)
    through the formant filters of one vowel per syllable, at ``syllable_rate``."""
    f0, rate = c.jit(f0), c.jit(syllable_rate, 0.06)
    if whisper:
        src = _white(c, c.n)
    else:
        src = _osc(c, f0 * (1.0 + intonation * _lfo(c, 2.0)), _harm(30, -12.0))
        src += 0.05 * _white(c, c.n)  # aspiration
    pos = rate * c.t + c.rng.uniform(0.0, 1.0)
    syllable = np.floor(pos).astype(int)
    frac = pos - syllable
    bounds = np.flatnonzero(np.diff(syllable)) + 1
    # One filter per vowel, scaled to equal output level (formant gains differ by 20 dB),
    # measured on the first 0.1 s of source (>= 10 glottal periods).
    filters = {}
    for v in dict.fromkeys(vowels):  # not set(): its order depends on the hash seed
        sos = _formant_sos(c, (f * scale for f in _VOWELS[v]))
        filters[v] = (sos, 1.0 / _rms(sosfilt(sos, src[: c.fs // 10])))
    warm = int(0.03 * c.fs)  # the resonators settle within ~30 ms
    out = np.zeros(c.n)
    for i0, i1 in zip(np.r_[0, bounds], np.r_[bounds, c.n], strict=True):
        sos, gain = filters[vowels[syllable[i0] % len(vowels)]]
        y = sosfilt(sos, src[max(0, i0 - warm) : i1])
        out[i0:i1] = gain * y[y.size - (i1 - i0) :]
    # Open and close each syllable (consonant dips), never to silence.
    return out * (0.25 + 0.75 * np.sin(np.pi * frac) ** 2)


# Birds, barks --------------------------------------------------------------------------------
def _g_calls(
    c: _Ctx,
    rate: float,
    f_start: float,
    f_end: float,
    dur: float,
    partials: Partials = ((1.0, 1.0),),
    spread: float = 1.0,
    vibrato: float = 0.0,
    poisson: bool = False,
    rt60: float = 0.6,
    wet: float = 0.25,
    floor_db: float | None = -24.0,
) -> np.ndarray:
    """Calls: exponential pitch sweeps from ``f_start`` to ``f_end`` over ``dur`` seconds."""
    times = _onsets(c, rate, poisson=poisson)
    dur = c.jit(dur, 0.05)
    f_start, f_end = c.jit(f_start), c.jit(f_end)
    t = _seg_t(c, dur)
    env = np.sin(np.pi * t / dur) ** 2
    shape = (f_end / f_start) ** (t / dur) * (1.0 + vibrato * _sin(30.0 * t))
    cycles = np.cumsum(shape) / c.fs
    phases = np.zeros(len(partials))

    def call(scale: float) -> np.ndarray:
        peak = f_start * scale * float(shape.max())
        f = f_start * scale * c.cap(peak) / peak  # the whole sweep below the band limit
        return env * _partials(f * cycles, partials, f * float(shape.max()), c.top, phases)

    scales = spread ** c.rng.uniform(-1.0, 1.0, times.size)
    x = _scatter(c, times, map(call, scales))
    return _floor(c, _room(c, x, rt60, wet), floor_db)


def _g_bark(
    c: _Ctx,
    rate: float,
    f0: float,
    dur: float,
    formants: tuple[float, ...],
    growl: bool = False,
    rt60: float = 0.5,
    wet: float = 0.3,
    floor_db: float | None = -24.0,
) -> np.ndarray:
    """Barks: a rough harmonic source with a rise-fall pitch, through vocal-tract formants.
    A growl is one continuous bark with strong vocal-fold flutter."""
    f0 = c.jit(f0)
    source = _harm(25, -6.0)
    if growl:
        src = _osc(c, f0 * (1.0 + 0.1 * _lfo(c, 3.0)), source) * (1.0 + 0.9 * _lfo(c, 30.0))
    else:
        times = _onsets(c, rate)
        t = _seg_t(c, c.jit(dur, 0.05))
        u = t / t[-1]
        env = np.sin(np.pi * u) ** 0.7 * np.exp(-3.0 * u)
        rise_fall = 1.0 + 0.4 * np.sin(np.pi * u)
        harm = env * _partials(
            f0 * np.cumsum(rise_fall) / c.fs, source, 1.4 * f0, c.top, np.zeros(len(source))
        )
        src = _scatter(c, times, (harm + 0.5 * env * _white(c, t.size) for _ in times))
    x = sosfilt(_formant_sos(c, [c.jit(f) for f in formants], bw=150.0), src)
    return _floor(c, _room(c, x, rt60, wet), floor_db)


# Insects -------------------------------------------------------------------------------------
def _g_insect(
    c: _Ctx,
    fc: float,
    pulse_rate: float,
    pulse_dur: float,
    group: int = 0,
    group_rate: float = 1.0,
    noisy: float = 0.0,
    chorus_db: float = -20.0,
) -> np.ndarray:
    """Stridulation: a carrier (a tone, or band noise ``noisy`` octaves wide for a cicada's
    tymbals) gated by pulses, ``group`` pulses per chirp at ``group_rate`` (0: a continuous
    trill). A quieter, detuned chorus of distant insects fills the gaps between chirps, as in
    any field recording."""

    def caller(scale: float, grouped: bool) -> np.ndarray:
        f = c.cap(c.jit(fc) * scale)
        if noisy:
            carrier = _spectrum_noise(c, _band(f, noisy))
        else:
            carrier = _osc(c, f, ((1.0, 1.0), (2.0, 0.1)))
        rate = c.jit(pulse_rate, 0.05)
        since = ((rate * c.t + c.rng.uniform(0.0, 1.0)) % 1.0) / rate  # s since pulse start
        gate = np.sin(np.pi * np.minimum(since / pulse_dur, 1.0)) ** 2
        if grouped and group:
            chirp_pos = group_rate * c.t + c.rng.uniform(0.0, 1.0)
            gate *= (chirp_pos % 1.0) < group * group_rate / rate
        return carrier * gate

    lead = caller(1.0, grouped=True)
    # Distant callers are not in step, so their chirps smear into a continuous trill.
    chorus = caller(0.96, grouped=False) + caller(1.03, grouped=False)
    return lead + _scaled(chorus, lead, chorus_db)


# Melodies ------------------------------------------------------------------------------------
def _g_melody(
    c: _Ctx,
    base: float,
    notes: tuple[int, ...],
    rate: float,
    partials: Partials,
    tau: float,
    decay_exp: float = 0.0,
    floor_db: float | None = -30.0,
) -> np.ndarray:
    """A repeating note sequence (semitones above ``base``) at ``rate`` notes per second."""
    base, rate = c.jit(base, 0.02), c.jit(rate, 0.05)
    start = int(c.rng.integers(len(notes)))
    times = np.arange(0.0, 1.0, 1.0 / rate) + c.rng.uniform(0.0, 0.5 / rate)
    pitches = [base * 2.0 ** (notes[(start + i) % len(notes)] / 12.0) for i in range(times.size)]
    dur = 1.0 / rate
    fade = np.minimum(1.0, 8.0 * (1.0 - _seg_t(c, dur) / dur))  # legato, no click at the end
    ring = _ringer(c, tau, partials, decay_exp, dur)
    segments = (ring(c.cap(p)) * fade for p in pitches)
    return _floor(c, _room(c, _scatter(c, times, segments), 0.4, 0.2), floor_db)


# --------------------------------------------------------------------------------------------
# The 102 classes: (name, generator, parameters), grouped by family
# --------------------------------------------------------------------------------------------

_CHURCH: Partials = (  # hum, prime, minor-third tierce, quint, nominal, upper partials
    (0.5, 0.6),
    (1.0, 1.0),
    (1.2, 0.7),
    (1.5, 0.4),
    (2.0, 0.8),
    (2.5, 0.3),
    (3.0, 0.25),
)
_TUBE: Partials = ((1.0, 1.0), (2.76, 0.5), (5.40, 0.25))  # free-free bar modes (chimes, box)
_GLASS: Partials = ((1.0, 1.0), (1.63, 0.5), (2.41, 0.35), (3.3, 0.2))
_BOWL: Partials = ((1.0, 1.0), (1.006, 0.8), (2.71, 0.4), (2.72, 0.3), (5.1, 0.15))
_DTMF = ((770.0, 1336.0), (770.0, 1336.0), (697.0, 1209.0), (697.0, 1477.0), (852.0, 1336.0))
_PENTA = (1.0, 9 / 8, 5 / 4, 3 / 2, 5 / 3)


def _part(db: float, gen: Callable[..., np.ndarray], **params: Any) -> Part:
    return (db, gen, params)


Row = tuple[str, Callable[..., np.ndarray], dict[str, Any]]

# Kept as one table so classes are easy to compare; hand-wrapped at 100 columns.
# fmt: off
_SOUNDS: tuple[Row, ...] = (
    # harmonic tones
    ("tone_sine_440", _g_tone, dict(f0=440.0, partials=((1.0, 1.0),))),
    ("tone_saw_110", _g_tone, dict(f0=110.0, partials=_harm(100, -6.0))),
    ("tone_square_220", _g_tone, dict(f0=220.0, partials=_harm(16, -6.0, odd=True))),
    ("tone_triangle_330", _g_tone, dict(f0=330.0, partials=_harm(6, -12.0, odd=True))),
    ("tone_organ_262", _g_tone, dict(f0=262.0,
        partials=((1.0, 1.0), (2.0, 0.7), (3.0, 0.4), (4.0, 0.5), (8.0, 0.3)))),
    ("tone_reed_196", _g_tone, dict(f0=196.0, partials=_harm(25, -3.0), vibrato=0.006)),
    ("tone_flute_660", _g_tone, dict(f0=660.0, partials=((1.0, 1.0), (2.0, 0.25), (3.0, 0.1)),
        vibrato=0.01, breath_db=-18.0)),
    # hums
    ("hum_mains_50", _g_hum, dict(f0=50.0,
        partials=((1.0, 1.0), (2.0, 0.3), (3.0, 0.5), (5.0, 0.2)))),
    ("hum_mains_60", _g_hum, dict(f0=60.0, partials=_harm(9, -4.0, odd=True))),
    ("hum_transformer_100", _g_hum, dict(f0=100.0,
        partials=((1.0, 1.0), (2.0, 0.6), (3.0, 0.3), (4.0, 0.25), (6.0, 0.1)))),
    ("hum_buzz_120", _g_hum, dict(f0=120.0, partials=_harm(80, -3.0))),
    ("hum_drone_70", _g_hum, dict(f0=70.0, partials=_harm(3, -8.0), beat=0.7, floor_db=-20.0)),
    # sirens and chirps
    ("siren_wail", _g_siren, dict(f_lo=600.0, f_hi=1400.0, rate=1.0, shape="sine",
        partials=_harm(4, -10.0))),
    ("siren_yelp", _g_siren, dict(f_lo=700.0, f_hi=1600.0, rate=7.0, shape="sine",
        partials=_harm(4, -10.0))),
    ("siren_hilo", _g_siren, dict(f_lo=440.0, f_hi=585.0, rate=2.0, shape="square",
        partials=_harm(8, -6.0, odd=True))),
    ("chirp_up", _g_siren, dict(f_lo=300.0, f_hi=3000.0, rate=4.0, shape="up",
        partials=((1.0, 1.0),))),
    ("chirp_down", _g_siren, dict(f_lo=250.0, f_hi=2500.0, rate=6.0, shape="down",
        partials=_harm(3, -6.0))),
    ("alarm_warble", _g_siren, dict(f_lo=2000.0, f_hi=2600.0, rate=12.0, shape="tri",
        partials=((1.0, 1.0),))),
    # coloured noise and band noise
    ("noise_white", _g_colour, dict(alpha=0.0)),
    ("noise_pink", _g_colour, dict(alpha=1.0)),
    ("noise_brown", _g_colour, dict(alpha=2.0)),
    ("noise_blue", _g_colour, dict(alpha=-1.0)),
    ("noise_band_250", _g_band, dict(fc=250.0, width=0.4)),
    ("noise_band_1k", _g_band, dict(fc=1000.0, width=0.3)),
    ("noise_band_3k", _g_band, dict(fc=3000.0, width=0.3)),
    ("noise_hiss_5k", _g_band, dict(fc=5000.0, width=0.6)),
    # wind and fans
    ("wind_gusty", _g_wind, dict(fc=300.0, width=1.2, gust=1.5, depth=0.8)),
    ("wind_howl", _g_wind, dict(fc=500.0, width=0.25, gust=1.0, depth=0.6, whistle_db=-6.0)),
    ("fan_ceiling", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=400.0, width=1.5, am=(3.0, 0.5, "sine")),
        _part(-12.0, _g_hum, f0=50.0, partials=_harm(3, -6.0)),
    ))),
    ("fan_desk", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=1200.0, width=1.0, am=(40.0, 0.3, "sine")),
        _part(-8.0, _g_hum, f0=100.0, partials=_harm(6, -6.0)),
    ))),
    ("fan_computer", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=2000.0, width=1.5),
        _part(-6.0, _g_tone, f0=2200.0, partials=((1.0, 1.0),)),
        _part(-12.0, _g_hum, f0=300.0, partials=_harm(4, -6.0)),
    ))),
    # ticks
    ("tick_clock", _g_impacts, dict(rate=2.0, fc=2800.0, tau=0.004,
        sub=((0.0, 1.0, 1.0), (0.25, 0.7, 0.85)))),
    ("tick_watch", _g_impacts, dict(rate=8.0, fc=5000.0, tau=0.0015, click_fc=5000.0, rt60=0.2,
        wet=0.1)),
    ("tick_metronome", _g_impacts, dict(rate=3.0, fc=1800.0, tau=0.008, click_fc=2000.0, rt60=0.6,
        wet=0.3)),
    ("tick_geiger", _g_impacts, dict(rate=30.0, fc=4000.0, tau=0.0005, ring_db=None,
        click_fc=4000.0, click_width=2.0, poisson=True, rt60=0.1, wet=0.05)),
    # knocks
    ("knock_door", _g_impacts, dict(rate=6.0, fc=180.0, tau=0.025, click_fc=1500.0, rt60=0.5,
        wet=0.3)),
    ("knock_table", _g_impacts, dict(rate=4.0, fc=400.0, tau=0.015, click_fc=2500.0, rt60=0.3,
        wet=0.2)),
    ("knock_hammer", _g_impacts, dict(rate=3.0, fc=1000.0, tau=0.05,
        partials=((1.0, 1.0), (2.4, 0.6), (4.6, 0.4)), click_fc=500.0, rt60=0.6, wet=0.2)),
    ("knock_woodblock", _g_impacts, dict(rate=5.0, fc=900.0, tau=0.02,
        partials=((1.0, 1.0), (2.6, 0.3)), click_fc=3000.0, rt60=0.4, wet=0.2)),
    # footsteps (heel then toe)
    ("footsteps_walk", _g_impacts, dict(rate=2.0, fc=110.0, tau=0.03, click_fc=2500.0,
        click_tau=0.02, click_db=-12.0, sub=((0.0, 1.0, 1.0), (0.07, 0.6, 1.3)), rt60=0.5,
        wet=0.3)),
    ("footsteps_run", _g_impacts, dict(rate=4.0, fc=90.0, tau=0.02, click_fc=3000.0, click_tau=0.03,
        click_db=-8.0, sub=((0.0, 1.0, 1.0), (0.03, 0.8, 1.2)), rt60=0.4, wet=0.25)),
    ("footsteps_heels", _g_impacts, dict(rate=3.0, fc=2500.0, tau=0.01,
        partials=((1.0, 1.0), (1.5, 0.5)), click_fc=4000.0, sub=((0.0, 1.0, 1.0), (0.05, 0.4, 0.6)),
        rt60=0.9, wet=0.45)),
    ("footsteps_gravel", _g_impacts, dict(rate=2.0, fc=150.0, tau=0.02, ring_db=-10.0,
        click_fc=3500.0, click_width=1.5, click_tau=0.08, click_db=0.0, rt60=0.2, wet=0.1)),
    # typing (press then release)
    ("typing_laptop", _g_impacts, dict(rate=9.0, fc=3000.0, tau=0.002, click_fc=3000.0,
        sub=((0.0, 1.0, 1.0), (0.06, 0.4, 1.1)), rt60=0.2, wet=0.1)),
    ("typing_mechanical", _g_impacts, dict(rate=12.0, fc=600.0, tau=0.006, click_fc=4500.0,
        click_db=0.0, sub=((0.0, 1.0, 1.0), (0.04, 0.6, 1.2)), rt60=0.3, wet=0.15)),
    ("typewriter", _g_impacts, dict(rate=6.0, fc=220.0, tau=0.03, click_fc=2000.0, click_db=0.0,
        partials=((1.0, 1.0), (3.1, 0.5), (7.3, 0.4)), rt60=0.5, wet=0.25)),
    # bells
    ("bell_church", _g_struck, dict(f0=330.0, ratios=_CHURCH, tau=0.9, rate=1.0, rt60=1.5,
        wet=0.3)),
    ("bell_hand", _g_struck, dict(f0=880.0, ratios=((1.0, 1.0), (3.0, 0.5), (5.1, 0.2)), tau=0.5,
        rate=2.0)),
    ("bell_bicycle", _g_struck, dict(f0=2600.0, ratios=((1.0, 1.0), (1.48, 0.6), (2.1, 0.3)),
        tau=0.12, rate=14.0)),
    ("bell_chimes", _g_struck, dict(f0=1200.0, ratios=_TUBE, tau=0.4, rate=7.0, pitches=_PENTA,
        poisson=True)),
    ("bell_singing_bowl", _g_struck, dict(f0=300.0, ratios=_BOWL, tau=1.5, rate=1.0,
        decay_exp=0.3)),
    # glass
    ("glass_clink", _g_struck, dict(f0=3000.0, ratios=_GLASS, tau=0.1, rate=4.0,
        pitches=(1.0, 1.12))),
    ("glass_wine_ring", _g_struck, dict(f0=700.0, ratios=((1.0, 1.0), (2.35, 0.4), (4.1, 0.2)),
        tau=1.2, rate=1.0, decay_exp=0.2)),
    ("glass_harmonica", _g_mix, dict(parts=(
        _part(0.0, _g_tone, f0=880.0, partials=((1.0, 1.0), (2.0, 0.05)), am=(0.8, 0.4, "random")),
        _part(-3.0, _g_tone, f0=1320.0, partials=((1.0, 1.0),), am=(0.8, 0.4, "random")),
        _part(-26.0, _g_band, fc=3000.0, width=0.8),
    ))),
    ("glass_shatter", _g_struck, dict(f0=2500.0, ratios=_GLASS, tau=0.03, rate=40.0, poisson=True,
        spread=2.4, decay_exp=0.3, rt60=0.4, wet=0.2)),
    # drips
    ("drip_water", _g_drips, dict(rate=5.0, f0=900.0, tau=0.025)),
    ("drip_faucet", _g_drips, dict(rate=10.0, f0=1500.0, tau=0.015, rt60=0.3, wet=0.2)),
    ("drip_cave", _g_drips, dict(rate=3.0, f0=600.0, tau=0.04, rt60=1.5, wet=0.6)),
    ("drip_bubbles", _g_drips, dict(rate=40.0, f0=900.0, tau=0.01, spread=2.2, chirp=3.0,
        poisson=True, rt60=0.2, wet=0.1)),
    # beep patterns
    ("beep_microwave", _g_beeps, dict(pattern="11110", unit=0.06, tones=((2000.0,),),
        partials=_harm(5, -9.0, odd=True))),
    ("beep_truck_reverse", _g_mix, dict(parts=(
        _part(0.0, _g_beeps, pattern="10", unit=0.45, tones=((1250.0,),), floor_db=None),
        _part(-8.0, _g_hum, f0=30.0, partials=_harm(12, -4.0), floor_db=-6.0),
    ))),
    ("beep_smoke_alarm", _g_beeps, dict(pattern="110", unit=0.1, tones=((3150.0,),),
        partials=((1.0, 1.0), (2.0, 0.3), (3.0, 0.2)))),
    ("beep_heart_monitor", _g_mix, dict(parts=(
        _part(0.0, _g_beeps, pattern="1000000", unit=0.1, tones=((880.0,),), floor_db=None),
        _part(-14.0, _g_band, fc=600.0, width=1.0, am=(0.4, 0.6, "sine")),
    ))),
    ("beep_morse", _g_beeps, dict(pattern=_morse("... --- ..."), unit=0.03, tones=((700.0,),))),
    ("beep_dtmf", _g_beeps, dict(pattern="110", unit=0.05, tones=_DTMF)),
    # formant speech
    ("speech_male", _g_speech, dict(f0=110.0, vowels=("a", "e", "i", "o", "u"), syllable_rate=4.0)),
    ("speech_female", _g_speech, dict(f0=210.0, vowels=("i", "a", "u", "e"), syllable_rate=4.5,
        scale=1.17)),
    ("speech_child", _g_speech, dict(f0=300.0, vowels=("ae", "i", "o"), syllable_rate=5.0,
        scale=1.3)),
    ("speech_whisper", _g_speech, dict(f0=1.0, vowels=("a", "er", "i", "o"), syllable_rate=4.0,
        scale=1.1, whisper=True)),
    ("speech_chant", _g_speech, dict(f0=130.0, vowels=("o", "u"), syllable_rate=1.0,
        intonation=0.02)),
    # birds
    ("bird_chirp", _g_calls, dict(rate=7.0, f_start=4000.0, f_end=2500.0, dur=0.05)),
    ("bird_trill", _g_calls, dict(rate=26.0, f_start=3400.0, f_end=3000.0, dur=0.03, rt60=0.3,
        wet=0.1)),
    ("bird_warble", _g_calls, dict(rate=10.0, f_start=2000.0, f_end=3200.0, dur=0.09, spread=1.4,
        poisson=True)),
    ("bird_owl_hoot", _g_calls, dict(rate=2.0, f_start=400.0, f_end=360.0, dur=0.3,
        partials=((1.0, 1.0), (2.0, 0.2)), rt60=1.2, wet=0.4)),
    ("bird_dove_coo", _g_calls, dict(rate=3.0, f_start=550.0, f_end=480.0, dur=0.35,
        partials=((1.0, 1.0), (2.0, 0.3), (3.0, 0.1)), vibrato=0.03)),
    # crickets and other insects
    ("cricket_field", _g_insect, dict(fc=4200.0, pulse_rate=30.0, pulse_dur=0.02, group=4,
        group_rate=2.5, chorus_db=-14.0)),
    ("cricket_tree", _g_insect, dict(fc=2800.0, pulse_rate=45.0, pulse_dur=0.015)),
    ("katydid", _g_insect, dict(fc=5500.0, pulse_rate=12.0, pulse_dur=0.05, group=3, group_rate=1.6,
        noisy=0.3, chorus_db=-12.0)),
    ("cicada", _g_insect, dict(fc=4200.0, pulse_rate=110.0, pulse_dur=0.006, noisy=0.15)),
    # melodies
    ("melody_scale_sine", _g_melody, dict(base=523.0, notes=(0, 2, 4, 5, 7, 9, 11, 12), rate=8.0,
        partials=((1.0, 1.0),), tau=1.0)),
    ("melody_pentatonic", _g_melody, dict(base=440.0, notes=(0, 2, 4, 7, 9, 7, 4, 2), rate=5.0,
        partials=_harm(5, -12.0, odd=True), tau=0.5)),
    ("melody_music_box", _g_melody, dict(base=1046.0, notes=(0, 7, 12, 16, 19, 16, 12, 7), rate=6.0,
        partials=_TUBE, tau=0.25, decay_exp=0.5)),
    ("melody_bass", _g_melody, dict(base=55.0, notes=(0, 0, 7, 5), rate=4.0,
        partials=_harm(20, -9.0), tau=0.3)),
    ("melody_arpeggio_pluck", _g_melody, dict(base=196.0, notes=(0, 4, 7, 12, 7, 4), rate=9.0,
        partials=_harm(20, -4.0), tau=0.15, decay_exp=1.0)),
    # rain
    ("rain_light", _g_mix, dict(parts=(
        _part(0.0, _g_drips, rate=25.0, f0=2500.0, tau=0.008, spread=2.0, poisson=True,
            floor_db=None),
        _part(-10.0, _g_colour, alpha=1.0),
    ))),
    ("rain_heavy", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=4500.0, width=1.2),
        _part(-10.0, _g_colour, alpha=2.0),
        _part(-6.0, _g_drips, rate=150.0, f0=2000.0, tau=0.006, spread=2.0, poisson=True,
            floor_db=None),
    ))),
    ("rain_roof", _g_mix, dict(parts=(
        _part(0.0, _g_impacts, rate=60.0, fc=300.0, tau=0.02, click_fc=800.0, poisson=True,
            floor_db=None),
        _part(-6.0, _g_colour, alpha=2.0),
    ))),
    ("rain_window", _g_mix, dict(parts=(
        _part(0.0, _g_impacts, rate=40.0, fc=4000.0, tau=0.003, click_fc=4000.0, poisson=True,
            floor_db=None),
        _part(-8.0, _g_drips, rate=8.0, f0=1200.0, tau=0.02, floor_db=None),
        _part(-16.0, _g_colour, alpha=1.0),
    ))),
    # applause
    ("applause_crowd", _g_impacts, dict(rate=300.0, fc=1.0, tau=0.006, ring_db=None,
        click_fc=1300.0, click_width=0.8, click_tau=0.006, click_db=0.0, poisson=True, rt60=0.8,
        wet=0.5, floor_db=None)),
    ("applause_small", _g_impacts, dict(rate=25.0, fc=1.0, tau=0.01, ring_db=None, click_fc=1400.0,
        click_width=0.8, click_tau=0.01, click_db=0.0, poisson=True, rt60=0.5, wet=0.3)),
    ("clapping_rhythm", _g_impacts, dict(rate=4.0, fc=1.0, tau=0.012, ring_db=None, click_fc=1200.0,
        click_width=0.7, click_tau=0.012, click_db=0.0, rt60=0.6, wet=0.35)),
    # barks
    ("dog_bark", _g_bark, dict(rate=3.0, f0=500.0, dur=0.13, formants=(900.0, 1800.0, 3000.0))),
    ("dog_yap_small", _g_bark, dict(rate=5.0, f0=1000.0, dur=0.07, formants=(1500.0, 3000.0))),
    ("dog_woof_big", _g_bark, dict(rate=2.0, f0=200.0, dur=0.22, formants=(500.0, 1200.0),
        rt60=0.8)),
    ("dog_growl", _g_bark, dict(rate=1.0, f0=95.0, dur=1.0, formants=(400.0, 900.0, 2200.0),
        growl=True)),
    # appliance mixtures
    ("fridge", _g_mix, dict(parts=(
        _part(0.0, _g_hum, f0=50.0, partials=((1.0, 1.0), (2.0, 0.6), (3.0, 0.2))),
        _part(-8.0, _g_band, fc=150.0, width=1.0, am=(2.0, 0.3, "random")),
        _part(-22.0, _g_band, fc=2500.0, width=0.8),
    ))),
    ("washing_machine", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=500.0, width=1.0, am=(1.1, 0.8, "sine")),
        _part(-10.0, _g_hum, f0=300.0, partials=_harm(3, -4.0)),
        _part(-6.0, _g_impacts, rate=1.0, fc=90.0, tau=0.05, click_db=None, floor_db=None),
    ))),
    ("vacuum_cleaner", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=1500.0, width=1.5),
        _part(-8.0, _g_tone, f0=1100.0, partials=_harm(3, -6.0)),
        _part(-10.0, _g_hum, f0=130.0, partials=_harm(4, -6.0)),
    ))),
    ("hair_dryer", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=2500.0, width=1.2),
        _part(-14.0, _g_hum, f0=280.0, partials=_harm(6, -3.0)),
    ))),
    ("dishwasher", _g_mix, dict(parts=(
        _part(0.0, _g_band, fc=900.0, width=1.3, am=(3.0, 0.7, "random")),
        _part(-8.0, _g_hum, f0=60.0, partials=_harm(4, -4.0)),
        _part(-12.0, _g_drips, rate=20.0, f0=1000.0, tau=0.01, poisson=True, floor_db=None),
    ))),
    ("microwave_oven", _g_mix, dict(parts=(
        _part(0.0, _g_hum, f0=120.0, partials=_harm(25, -4.0)),
        _part(-6.0, _g_band, fc=700.0, width=1.2),
    ))),
    ("blender", _g_mix, dict(parts=(
        _part(0.0, _g_tone, f0=300.0, partials=_harm(15, -5.0), am=(15.0, 0.4, "random")),
        _part(-4.0, _g_band, fc=2500.0, width=0.8, am=(15.0, 0.5, "random")),
    ))),
)
# fmt: on

SOUND_NAMES: tuple[str, ...] = tuple(name for name, _, _ in _SOUNDS)
_GENERATORS = {name: (gen, params) for name, gen, params in _SOUNDS}


# --------------------------------------------------------------------------------------------
# Splits
# --------------------------------------------------------------------------------------------


def _split_sizes(n: int) -> dict[str, int]:
    """73/11/18 scaled to ``n`` items: floors, then the largest remainders get the rest."""
    total = sum(SPLIT_SIZES.values())
    exact = {k: n * v / total for k, v in SPLIT_SIZES.items()}
    sizes = {k: int(v) for k, v in exact.items()}
    for k in sorted(exact, key=lambda k: sizes[k] - exact[k])[: n - sum(sizes.values())]:
        sizes[k] += 1
    return sizes


def _split(names: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Cuts a fixed-seed permutation of ``names``: its first 73/102 are train, the next 11/102
    val, the rest test (sizes from ``_split_sizes``); each part keeps ``names`` order."""
    perm = np.random.default_rng(SPLIT_SEED).permutation(len(names))
    out, start = {}, 0
    for split, size in _split_sizes(len(names)).items():
        chosen = set(perm[start : start + size].tolist())
        out[split] = tuple(name for i, name in enumerate(names) if i in chosen)
        start += size
    return out


def sound_family(name: str) -> str:
    """The family of a procedural class: the generator that makes it ("impacts", "mix", ...)."""
    return _GENERATORS[name][0].__name__.removeprefix("_g_")


def stratified_split(
    names: tuple[str, ...], families: tuple[str, ...], seed: int
) -> dict[str, tuple[str, ...]]:
    """73/11/18 (scaled to ``len(names)``) drawn within each family: every family gives each
    split its share, rounded by largest remainders (ties in a seeded random order) so the
    totals are exact; each part keeps ``names`` order."""
    rng = np.random.default_rng(seed)
    sizes = _split_sizes(len(names))
    groups: dict[str, list[int]] = {}
    for i, f in enumerate(families):
        groups.setdefault(f, []).append(i)
    order = sorted(groups)
    counts = {f: {s: 0 for s in sizes} for f in order}
    left = dict(sizes)
    remainders = []
    for f in order:
        n = len(groups[f])
        for split, total in sizes.items():
            exact = n * total / len(names)
            counts[f][split] = int(exact)
            left[split] -= int(exact)
            remainders.append((exact - int(exact), rng.random(), f, split))
    for _, _, f, split in sorted(remainders, reverse=True):
        if left[split] > 0 and sum(counts[f].values()) < len(groups[f]):
            counts[f][split] += 1
            left[split] -= 1
    chosen: dict[str, set[int]] = {s: set() for s in sizes}
    for f in order:
        members = [groups[f][k] for k in rng.permutation(len(groups[f]))]
        start = 0
        for split in sizes:
            chosen[split].update(members[start : start + counts[f][split]])
            start += counts[f][split]
    return {s: tuple(n for i, n in enumerate(names) if i in chosen[s]) for s in sizes}


SOUND_FAMILIES: tuple[str, ...] = tuple(sound_family(n) for n in SOUND_NAMES)
UNHEARD_SPLITS: dict[str, tuple[str, ...]] = stratified_split(
    SOUND_NAMES, SOUND_FAMILIES, UNHEARD_SEED
)
ORIGINAL_SPLITS: dict[str, tuple[str, ...]] = _split(SOUND_NAMES)


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")


def _check_sounds(sounds: str) -> None:
    if sounds not in SOUND_SETS:
        raise ValueError(f"sounds must be one of {SOUND_SETS}, got {sounds!r}")


def sound_names(split: str, sounds: str) -> tuple[str, ...]:
    """Source sounds of an episode split: the telephone ("heard") or that split's share of the
    102 procedural classes ("unheard", or the first split "unheard-original": train, val and
    test never share a sound)."""
    _check_split(split)
    _check_sounds(sounds)
    if sounds == "heard":
        return (TELEPHONE,)
    return (UNHEARD_SPLITS if sounds == "unheard" else ORIGINAL_SPLITS)[split]


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _check_fs(fs: int) -> int:
    if isinstance(fs, bool) or not isinstance(fs, int | np.integer) or fs < MIN_FS:
        raise ValueError(f"fs must be an int >= {MIN_FS} Hz, got {fs!r}")
    return int(fs)


def _ctx(name: str, fs: int, variant: int) -> _Ctx:
    # crc32, not hash(): Python salts str hashes per process.
    return _Ctx(fs, zlib.crc32(f"{name}:{variant}".encode()), variant)


def telephone_ring(fs: int) -> np.ndarray:
    """The "heard" sound: 1 s of continuous electromechanical telephone ringing, float32."""
    fs = _check_fs(fs)
    return _finish(_g_telephone(_ctx(TELEPHONE, fs, 0)), fs)


def render_sound(name: str, fs: int, variant: int = 0) -> np.ndarray:
    """Exactly 1 s (``fs`` samples) of sound class ``name``, float32, RMS 0.1, bit-identical
    for the same (name, fs, variant). Variant 0 is the simulator's clip."""
    fs = _check_fs(fs)
    if isinstance(variant, bool) or not isinstance(variant, int | np.integer) or variant < 0:
        raise ValueError(f"variant must be an int >= 0, got {variant!r}")
    if name == TELEPHONE:
        return _finish(_g_telephone(_ctx(name, fs, variant)), fs)
    if name not in _GENERATORS:
        raise ValueError(
            f"name {name!r} is not a known sound; valid names include {TELEPHONE!r}, "
            f"{', '.join(repr(n) for n in SOUND_NAMES[:4])}, ... ({len(SOUND_NAMES)} in all)"
        )
    gen, params = _GENERATORS[name]
    return _finish(gen(_ctx(name, fs, variant), **params), fs)


# --------------------------------------------------------------------------------------------
# User wav folders (SoundSpaces ships sounds/1s_all/*.wav)
# --------------------------------------------------------------------------------------------


def _to_float(data: np.ndarray) -> np.ndarray:
    """PCM of any wavfile dtype scaled to [-1, 1]."""
    if data.dtype == np.uint8:
        return (data.astype(np.float64) - 128.0) / 128.0
    if np.issubdtype(data.dtype, np.integer):
        return data.astype(np.float64) / float(-np.iinfo(data.dtype).min)
    return data.astype(np.float64)


def _read_wav(path: Path, fs: int) -> np.ndarray:
    try:
        rate, data = wavfile.read(path)
    except Exception as exc:  # scipy raises ValueError, EOFError, struct.error, ...
        raise ValueError(f"sound_folder: cannot read wav file {path}: {exc}") from exc
    x = _to_float(data)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if x.size == 0 or not np.any(x) or not np.all(np.isfinite(x)):
        raise ValueError(f"sound_folder: wav file {path} is empty, all zeros or not finite")
    if rate != fs:
        g = np.gcd(int(rate), fs)
        x = resample_poly(x, fs // g, int(rate) // g)
    x = np.pad(x[:fs], (0, max(0, fs - x.size)))
    return np.clip(x, -1.0, 1.0).astype(np.float32)


def _wav_paths(folder: str | Path) -> list[Path]:
    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"sound_folder {str(path)!r} does not exist or is not a directory")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".wav" and p.is_file())
    if not files:
        raise ValueError(f"sound_folder {str(path)!r} contains no .wav files")
    return files


def load_wav_folder(folder: str | Path, fs: int) -> dict[str, np.ndarray]:
    """Every ``*.wav`` in ``folder`` (sorted; key = file name) as mono float32 of exactly
    ``fs`` samples: scaled to [-1, 1], channels averaged, resampled, trimmed or zero-padded."""
    fs = _check_fs(fs)
    return {p.name: _read_wav(p, fs) for p in _wav_paths(folder)}


# --------------------------------------------------------------------------------------------
# Sound bank
# --------------------------------------------------------------------------------------------


class SoundBank:
    """Source clips for the simulator, cached and read-only, with cached spectra.

    Without a folder the clips are procedural (``render_sound``, variant 0). With a folder the
    clips are its wav files, keyed by file name without ".wav" (episode files name sounds
    "telephone.wav"; episodes call it "telephone"): "heard" is the first file named
    ``telephone*.wav``; "unheard" splits all of the folder's files (the telephone included, as
    SoundSpaces' 1s_all does) with the same fixed-seed permutation as the procedural classes,
    in sizes proportional to 73/11/18 (exactly 73/11/18 for 102 files).
    """

    def __init__(self, fs: int, folder: str | Path | None = None) -> None:
        self.fs = _check_fs(fs)
        self.folder = None if folder is None else Path(folder)
        self._clips: dict[str, np.ndarray] = {}
        self._spectra: dict[tuple[str, int], np.ndarray] = {}
        if self.folder is None:
            self._all, self._splits = (TELEPHONE, *SOUND_NAMES), UNHEARD_SPLITS
        else:
            self._clips = {
                Path(k).stem: v for k, v in load_wav_folder(self.folder, self.fs).items()
            }
            for clip in self._clips.values():
                clip.flags.writeable = False
            self._all = tuple(self._clips)
            self._splits = _split(self._all)

    def names(self, split: str, sounds: str) -> tuple[str, ...]:
        """The source names an episode of ``split`` may use (see the class docstring)."""
        _check_split(split)
        _check_sounds(sounds)
        if self.folder is None:
            return sound_names(split, sounds)
        if sounds == "heard":
            phones = [n for n in self._all if n.lower().startswith(TELEPHONE)]
            if not phones:
                raise ValueError(
                    f"sound_folder {str(self.folder)!r} has no telephone*.wav for sounds='heard'"
                )
            return (phones[0],)
        if not self._splits[split]:
            raise ValueError(
                f"sound_folder {str(self.folder)!r} has too few .wav files "
                f"({len(self._all)}) to give split {split!r} any sound"
            )
        return self._splits[split]

    def get(self, name: str) -> np.ndarray:
        """The clip ``name`` (float32, fs samples), cached and read-only."""
        if name not in self._clips:
            if self.folder is not None or name not in self._all:
                raise ValueError(
                    f"name {name!r} is not in this sound bank; it has {len(self._all)} sounds, "
                    f"e.g. {', '.join(repr(n) for n in self._all[:4])}"
                )
            clip = render_sound(name, self.fs)
            clip.flags.writeable = False
            self._clips[name] = clip
        return self._clips[name]

    def spectrum(self, name: str, n: int) -> np.ndarray:
        """``scipy.fft.rfft(clip, n)``, cached per (name, n) and read-only (the simulator
        convolves the clip with room impulse responses by FFT)."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n must be a positive int, got {n!r}")
        key = (name, int(n))
        if key not in self._spectra:
            spec = scipy.fft.rfft(self.get(name), int(n))
            spec.flags.writeable = False
            self._spectra[key] = spec
        return self._spectra[key]
