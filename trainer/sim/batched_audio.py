"""The sound's part of a first visit, for many observations at once: convolution and spectrogram.

Per observation it is ``binaural_spectrogram(binaural_audio(clip, rir, fs))`` (observations.py,
spectrogram.py), the reference this module must equal (tests/test_batched_audio.py). Here the
missing observations of a vector step, each with its own RIR and possibly its own sound, go
through the same operations as arrays: one FFT call each way per group of ``CONV_GROUP`` rows
(pocketfft runs several rows' transforms in one pass of vector instructions: 3.4 -> 1.5 ms per
observation for the whole sound part on one core, docs/BENCHMARKS.md), every clip's full
spectrum made once per sound instead of once per call, the STFT in groups of ``STFT_GROUP``
(larger groups fall out of the cache and cost more per observation), the batch split across
the simulator's threads (pocketfft and numpy release the GIL). The arithmetic per observation
is the reference's, so the results are the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.fft as sfft

from .spectrogram import binaural_spectrogram

# Rows per convolution and per STFT call; measured 1-32 at 44.1 kHz on a 2-core Zen 5: 1 row
# 3.4 ms, 2 rows 2.1, 4 rows 1.6, 8 rows 1.5, 32 rows 1.5 (the STFT in 1 or 2 alike).
CONV_GROUP = 8
STFT_GROUP = 2


def full_spectrum(half: np.ndarray, n: int) -> np.ndarray:
    """All ``n`` bins, complex64, of a real signal whose ``rfft(x, n)`` is ``half``.

    The two ears are convolved as one complex signal (left + i right), which needs the clip's
    whole spectrum; ``binaural_audio`` rebuilds it on every call, a batch takes it ready.
    """
    half = half.astype(np.complex64, copy=False)
    return np.concatenate([half, np.conj(half[1 : n - len(half) + 1][::-1])])


def convolve(rirs: np.ndarray, clips: Sequence[np.ndarray], fs: int) -> np.ndarray:
    """``fftconvolve(clip_k, rir_k)[:fs]`` per ear for every row: rirs (B, 2, L) float32 and B
    full clip spectra (``full_spectrum``) -> (B, 2, fs) float32."""
    n = len(clips[0])
    ears = np.zeros((len(rirs), n), dtype=np.complex64)
    ears.real[:, :fs] = rirs[:, 0, :fs]
    ears.imag[:, :fs] = rirs[:, 1, :fs]
    spectra = sfft.fft(ears, axis=-1, overwrite_x=True)
    for row, clip in zip(spectra, clips, strict=True):
        row *= clip
    both = sfft.ifft(spectra, axis=-1, overwrite_x=True)[:, :fs]
    return np.stack([both.real, both.imag], axis=1)


def spectrograms(rirs: np.ndarray, clips: Sequence[np.ndarray], fs: int) -> np.ndarray:
    """The spectrograms of rows (B, 2, L) of RIRs, each heard with its clip: (B, F, T, 2)."""
    parts = []
    for i in range(0, len(rirs), CONV_GROUP):
        audio = convolve(rirs[i : i + CONV_GROUP], clips[i : i + CONV_GROUP], fs)
        parts += [
            binaural_spectrogram(audio[j : j + STFT_GROUP])
            for j in range(0, len(audio), STFT_GROUP)
        ]
    return np.concatenate(parts)


def spectrograms_in_parallel(
    rirs: np.ndarray,
    clips: Sequence[np.ndarray],
    fs: int,
    parallel: Callable[[Callable, list], list],
    threads: int,
) -> np.ndarray:
    """``spectrograms`` with the batch cut into one share per thread, run by ``parallel`` (a
    map over the simulator's threads); rows computed alone or in any share give the same
    numbers."""
    shares = [s for s in np.array_split(np.arange(len(rirs)), max(1, threads)) if len(s)]
    parts = parallel(lambda rows: spectrograms(rirs[rows], [clips[i] for i in rows], fs), shares)
    return np.concatenate(parts)
