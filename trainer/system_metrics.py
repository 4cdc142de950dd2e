"""System metrics of a training run: what the process and its machine were doing, as series.

A background thread samples every ``$AVNAV_SYSTEM_INTERVAL`` seconds (default 5; 0 turns it
off): the process's CPU and memory, the machine's load, the disk free where the run and the
spectrogram store write, and, for a run on CUDA, each of its GPUs through NVML
(nvidia-ml-py; absent without a driver). The training loop logs the newest sample with the
update it ends (``SystemSampler.take``), so the series are ordinary metric series under
``system/`` that every sink stores and the dashboard plots; the thread itself never talks to
a sink (they are not thread-safe). ``SimWait`` adds the share of the updates' time spent
stepping the simulator. ``machine_record`` is what a run records once about where it ran.
The keys and their meaning: tracking.SYSTEM_METRICS (in the catalog, docs/TRAINING.md).
"""

from __future__ import annotations

import os
import platform
import threading
from pathlib import Path

import psutil

from .files import free_bytes
from .hardware import cpu_info, first_core

INTERVAL_ENV = "AVNAV_SYSTEM_INTERVAL"
DEFAULT_INTERVAL_S = 5.0
MIB, GIB = 2**20, 2**30


def sampling_interval() -> float:
    """Seconds between samples from ``$AVNAV_SYSTEM_INTERVAL``; 0: no sampling."""
    raw = os.environ.get(INTERVAL_ENV, "").strip()
    if not raw:
        return DEFAULT_INTERVAL_S
    try:
        seconds = float(raw)
    except ValueError:
        raise ValueError(
            f"{INTERVAL_ENV}={raw!r}: expected seconds, e.g. 5 (0 turns it off)"
        ) from None
    if not 0 <= seconds < float("inf"):
        raise ValueError(f"{INTERVAL_ENV}={raw!r}: expected seconds >= 0 (0 turns it off)")
    return seconds


def machine_record() -> dict:
    """Where a run trains, once at its start: the CPU model, its flags and cores, and the host
    (the study's machine notes were written by hand before)."""
    model, flags = cpu_info()
    core = first_core()
    return {
        "cpu_model": model,
        # What tells CPU generations apart where the model name does not ("AMD EPYC").
        "cpu_family": core.get("cpu family"),
        "cpu_model_number": core.get("model"),
        "cpu_flags": sorted(flags),
        "cores": os.cpu_count(),
        "physical_cores": psutil.cpu_count(logical=False),
        "memory_gb": round(psutil.virtual_memory().total / GIB, 1),
        "host": platform.node(),
        "python": platform.python_version(),
    }


class _Gpus:
    """NVML handles of the CUDA devices this process sees, in torch's order (cuda:0, ...);
    empty where there is no NVML (no driver, no nvidia-ml-py) or no CUDA device."""

    def __init__(self):
        self.handles: list = []
        try:
            import pynvml
            import torch

            if not torch.cuda.is_available():
                return
            pynvml.nvmlInit()
        except Exception:  # ImportError, NVMLError (no driver): silently no GPU series
            return
        self.nvml = pynvml
        for i in range(torch.cuda.device_count()):
            handle = self._handle(i, torch.cuda.get_device_properties(i))
            if handle is not None:
                self.handles.append(handle)

    def _handle(self, index: int, props):
        """By UUID: CUDA's order (fastest first, CUDA_VISIBLE_DEVICES) need not be NVML's."""
        nvml = self.nvml
        uuid = getattr(props, "uuid", None)
        try:
            if uuid is not None:
                return nvml.nvmlDeviceGetHandleByUUID(f"GPU-{uuid}")
            return nvml.nvmlDeviceGetHandleByIndex(index)
        except nvml.NVMLError:
            return None

    def sample(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for i, handle in enumerate(self.handles):
            nvml = self.nvml
            try:
                util = nvml.nvmlDeviceGetUtilizationRates(handle).gpu
                memory = nvml.nvmlDeviceGetMemoryInfo(handle).used
                temp = nvml.nvmlDeviceGetTemperature(handle, nvml.NVML_TEMPERATURE_GPU)
            except nvml.NVMLError:  # a GPU that fell off the bus: its series stop, not the run
                continue
            out[f"system/gpu{i}/util"] = float(util)
            out[f"system/gpu{i}/mem_mb"] = memory / MIB
            out[f"system/gpu{i}/temp_c"] = float(temp)
        return out


class SimWait:
    """The share of the updates' wall time spent inside ``env.step``, since it was last read
    (two clock reads per step: the rollout loop times the call)."""

    def __init__(self):
        self.sim = self.total = 0.0

    def add(self, sim_seconds: float, update_seconds: float) -> None:
        self.sim += sim_seconds
        self.total += update_seconds

    def share(self) -> float | None:
        share = self.sim / self.total if self.total > 0 else None
        self.sim = self.total = 0.0
        return share


class SystemSampler:
    """Samples on a daemon thread every ``interval`` seconds; ``take()`` hands the newest
    sample over once (None while there is no new one). ``folders``: metric key -> a folder
    whose disk's free space is sampled."""

    def __init__(
        self,
        interval: float,
        folders: dict[str, Path],
        gpus: bool = False,
    ):
        self.interval = interval
        self.folders = folders
        self.process = psutil.Process()
        self.process.cpu_percent(None)  # the first call only starts psutil's interval
        self.gpus = _Gpus() if gpus else None
        self._latest: dict[str, float] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="system-metrics", daemon=True)

    def start(self) -> SystemSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                sample = self.sample()
            except Exception as exc:  # sampling must never end a run: say it once, stop
                print(f"system metrics stopped: {type(exc).__name__}: {exc}", flush=True)
                return
            with self._lock:
                self._latest = sample

    def sample(self) -> dict[str, float]:
        """One sample (about 100 us; docs/BENCHMARKS.md, "System metrics")."""
        p = self.process
        with p.oneshot():  # one read of /proc/self/stat for all three
            out = {
                "system/cpu_percent": p.cpu_percent(None),
                "system/rss_mb": p.memory_info().rss / MIB,
                "system/threads": float(p.num_threads()),
            }
        out["system/load_1m"] = os.getloadavg()[0]
        for key, folder in self.folders.items():
            try:
                out[key] = free_bytes(folder) / GIB
            except OSError:  # a folder on a disk that went away: that key skips a sample
                pass
        if self.gpus is not None:
            out.update(self.gpus.sample())
        return out

    def take(self) -> dict[str, float] | None:
        with self._lock:
            sample, self._latest = self._latest, None
        return sample


def start_sampler(out_dir: Path, spectra_dir: Path, cuda: bool) -> SystemSampler | None:
    """The run's sampler, started; None when ``$AVNAV_SYSTEM_INTERVAL`` is 0."""
    interval = sampling_interval()
    if interval == 0:
        return None
    folders = {"system/disk_free_gb": out_dir, "system/spectra_disk_free_gb": spectra_dir}
    return SystemSampler(interval, folders, gpus=cuda).start()
