"""The SoundSpaces binaural spectrogram (docs/SIMULATOR.md).

SoundSpaces computes, per ear, ``librosa.stft(x, n_fft=512, hop_length=160, win_length=400)``
(centred frames, reflect padding as in the librosa releases it used), takes the magnitude,
mean-pools 4x4 blocks with ``skimage.measure.block_reduce`` (which pads with zeros) and applies
``log1p``; the two ears are stacked last. 1 s at 16 kHz gives 65x26x2, at 44.1 kHz 65x69x2.
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft

N_FFT = 512
HOP = 160
WIN = 400
POOL = 4


def _window() -> np.ndarray:
    # librosa: periodic Hann of win_length, zero-padded to n_fft in the centre.
    w = np.zeros(N_FFT)
    start = (N_FFT - WIN) // 2
    w[start : start + WIN] = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(WIN) / WIN)
    return w


# Single precision halves the cost (1.2e-7 from double precision after log1p).
_WINDOW = _window().astype(np.float32)


def stft_magnitude(x: np.ndarray) -> np.ndarray:
    """|STFT| of signals (..., n): (..., 257, 1 + n // 160), in float32."""
    x = np.asarray(x, dtype=np.float32)
    padded = np.pad(x, [(0, 0)] * (x.ndim - 1) + [(N_FFT // 2, N_FFT // 2)], mode="reflect")
    frames = np.lib.stride_tricks.sliding_window_view(padded, N_FFT, axis=-1)[..., ::HOP, :]
    return np.abs(sfft.rfft(frames * _WINDOW, axis=-1)).swapaxes(-1, -2)


def pool_log1p(mag: np.ndarray) -> np.ndarray:
    """4x4 mean pooling over the last two axes with zero padding, then log1p."""
    f, t = mag.shape[-2:]
    padded = np.zeros((*mag.shape[:-2], f + -f % POOL, t + -t % POOL), dtype=mag.dtype)
    padded[..., :f, :t] = mag
    # Strided sums of the 4 rows and 4 columns of each block: a reduction over length-4 axes
    # (reshape + mean) costs 8x more.
    rows = sum(padded[..., i::POOL, :] for i in range(POOL))
    blocks = sum(rows[..., i::POOL] for i in range(POOL))
    return np.log1p(blocks * np.asarray(1 / POOL**2, dtype=mag.dtype))


def binaural_spectrogram(audio: np.ndarray) -> np.ndarray:
    """Spectrogram of binaural audio (..., 2, n) -> (..., 65, T, 2) float32."""
    spec = pool_log1p(stft_magnitude(audio))  # (..., 2, 65, T)
    return np.moveaxis(spec, -3, -1).astype(np.float32)
