"""The spectrogram against an independent reference: STFT -> 4x4 mean pool -> log1p."""

import numpy as np
import pytest
from scipy.signal import get_window

from trainer.sim.spectrogram import binaural_spectrogram


def reference(x: np.ndarray) -> np.ndarray:
    """librosa-style centred STFT (reflect padding, periodic Hann 400 in 512), frame by frame."""
    n_fft, hop, win = 512, 160, 400
    window = np.zeros(n_fft)
    window[56:456] = get_window("hann", win, fftbins=True)
    padded = np.pad(x, n_fft // 2, mode="reflect")
    frames = 1 + len(x) // hop
    mag = np.zeros((n_fft // 2 + 1, frames))
    for t in range(frames):
        mag[:, t] = np.abs(np.fft.rfft(padded[t * hop : t * hop + n_fft] * window))
    # skimage.measure.block_reduce(mag, (4, 4), np.mean): pad with zeros to whole blocks.
    f_blocks, t_blocks = -(-mag.shape[0] // 4), -(-mag.shape[1] // 4)
    canvas = np.zeros((4 * f_blocks, 4 * t_blocks))
    canvas[: mag.shape[0], : mag.shape[1]] = mag
    pooled = np.zeros((f_blocks, t_blocks))
    for i in range(f_blocks):
        for j in range(t_blocks):
            pooled[i, j] = canvas[4 * i : 4 * i + 4, 4 * j : 4 * j + 4].mean()
    return np.log1p(pooled)


@pytest.mark.parametrize("fs,shape", [(16000, (65, 26, 2)), (44100, (65, 69, 2))])
def test_matches_reference(fs, shape):
    rng = np.random.default_rng(fs)
    t = np.arange(fs) / fs
    audio = np.stack(
        [
            0.3 * np.sin(2 * np.pi * 440 * t) + 0.05 * rng.standard_normal(fs),
            0.1 * np.sign(np.sin(2 * np.pi * 3 * t)) * rng.standard_normal(fs),
        ]
    )
    spec = binaural_spectrogram(audio)
    assert spec.shape == shape and spec.dtype == np.float32
    for ear in range(2):
        assert np.abs(spec[..., ear] - reference(audio[ear])).max() < 1e-5


def test_batched_and_silent():
    audio = np.random.default_rng(0).standard_normal((3, 4, 2, 16000))
    spec = binaural_spectrogram(audio)
    assert spec.shape == (3, 4, 65, 26, 2)
    assert np.allclose(spec[1, 2], binaural_spectrogram(audio[1, 2]), atol=1e-6)
    assert (binaural_spectrogram(np.zeros((2, 16000))) == 0).all()
