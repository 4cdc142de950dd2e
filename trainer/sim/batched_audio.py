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
is the reference's, so the results are the same numbers. A run on a GPU (``use_device``) runs
the same operations in torch there: the same numbers to float32 rounding (~1e-6 in log1p
units), and the spectrogram tables on disk may hold either.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence

import numpy as np
import scipy.fft as sfft

from .spectrogram import _WINDOW, HOP, N_FFT, POOL, binaural_spectrogram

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
    """The spectrograms of rows (B, 2, L) of RIRs, each heard with its clip: (B, F, T, 2); on
    the torch device ``use_device`` set, if any."""
    if _DEVICE is not None:
        return spectrograms_torch(rirs, clips, fs, _DEVICE)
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
    numbers. With a torch device set (``use_device``), the whole batch runs there."""
    if _DEVICE is not None:  # one batch on the device, not a small one per thread
        threads = 1
    shares = [s for s in np.array_split(np.arange(len(rirs)), max(1, threads)) if len(s)]
    parts = parallel(lambda rows: spectrograms(rirs[rows], [clips[i] for i in rows], fs), shares)
    return np.concatenate(parts)


# ---- the same on a torch device (a run on CUDA: `use_device`) -------------------------------

_DEVICE: str | None = None  # None: numpy and scipy on the simulator's threads (above)
_DEVICE_CLIPS: OrderedDict = OrderedDict()  # id(clip) -> (clip, its tensor on the device)
DEVICE_CLIPS = 128  # clip spectra kept on the device (~0.7 MB each at 44.1 kHz)


def use_device(device: str | None) -> None:
    """Run the sound's part of every batch on the torch ``device`` ("cuda", "cuda:1"; "cpu"
    runs the torch path on the CPU, as the tests do), or None: numpy and scipy (the default;
    on a CPU they measured faster than torch, docs/BENCHMARKS.md). A run training on CUDA
    sets it (trainer/train.py); the RIRs are still computed on the CPU."""
    global _DEVICE
    if device is not None:
        import torch

        torch.empty(0, device=device)  # an unknown or absent device fails here, not mid-step
    _DEVICE = device
    _DEVICE_CLIPS.clear()


def audio_device() -> str | None:
    """The device ``use_device`` set (None: numpy and scipy)."""
    return _DEVICE


def _clip_tensor(clip: np.ndarray, device: str):
    """A clip's full spectrum on ``device``, copied there once while it stays in use."""
    import torch

    kept = _DEVICE_CLIPS.get(id(clip))
    if kept is not None and kept[0] is clip:  # the array held here: its id is not reused
        _DEVICE_CLIPS.move_to_end(id(clip))
        return kept[1]
    tensor = torch.from_numpy(np.ascontiguousarray(clip, dtype=np.complex64)).to(device)
    _DEVICE_CLIPS[id(clip)] = (clip, tensor)
    while len(_DEVICE_CLIPS) > DEVICE_CLIPS:
        _DEVICE_CLIPS.popitem(last=False)
    return tensor


def spectrograms_torch(
    rirs: np.ndarray, clips: Sequence[np.ndarray], fs: int, device: str
) -> np.ndarray:
    """``spectrograms`` in torch on ``device``, the same operations in float32 (the same
    numbers to float32 rounding, tests/test_batched_audio.py): (B, 2, L) RIRs -> (B, F, T, 2)."""
    import torch
    import torch.nn.functional as F

    with torch.no_grad():
        n = len(clips[0])
        r = torch.from_numpy(np.ascontiguousarray(rirs[:, :, :fs], dtype=np.float32)).to(device)
        ears = torch.zeros((len(rirs), n), dtype=torch.complex64, device=device)
        ears[:, :fs] = torch.complex(r[:, 0], r[:, 1])  # both ears as one complex signal
        spectra = torch.fft.fft(ears, dim=-1)
        spectra *= torch.stack([_clip_tensor(c, device) for c in clips])
        both = torch.fft.ifft(spectra, dim=-1)[:, :fs]
        audio = torch.stack([both.real, both.imag], dim=1)  # (B, 2, fs)
        padded = F.pad(audio, (N_FFT // 2, N_FFT // 2), mode="reflect")
        frames = padded.unfold(-1, N_FFT, HOP)  # (B, 2, T, N_FFT)
        window = torch.from_numpy(_WINDOW).to(device)
        mag = torch.fft.rfft(frames * window, dim=-1).abs().transpose(-1, -2)  # (B, 2, 257, T)
        f, t = mag.shape[-2:]
        mag = F.pad(mag, (0, -t % POOL, 0, -f % POOL))  # zeros, as skimage's block_reduce
        pooled = F.avg_pool2d(mag.reshape(-1, 1, *mag.shape[-2:]), POOL).reshape(
            len(rirs), 2, (f + -f % POOL) // POOL, (t + -t % POOL) // POOL
        )
        return torch.log1p(pooled).permute(0, 2, 3, 1).contiguous().cpu().numpy()
