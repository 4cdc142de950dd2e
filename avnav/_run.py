"""``avnav.init`` and the ``Run`` a training script logs to.

``log()`` only checks its values and appends them to a list (a few microseconds); a background
thread writes what was logged to the run's spool every half second and sends the spool to the
store, so a slow or unreachable server never slows training, and nothing logged is lost while
it is down: the spool is sent when it is back (or later, by ``avnav sync``).
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import io
import json
import math
import operator
import os
import re
import shutil
import socket
import sys
import threading
import time
import uuid
import warnings
from pathlib import Path
from typing import Any

from ._sender import Sender, warn
from ._spool import Spool, default_root
from ._transport import Refused, Unreachable, to_json, transport

MAX_KEY = 100  # the store's metric key column
FLUSH_SECONDS = 0.5  # logged points reach the spool (and the store, when up) this often
HEARTBEAT_SECONDS = 5.0  # the server's heartbeat timeout is 60 s by default
MAX_BACKOFF = 30.0
# Metric names of an episode, as the store keeps them ("sr" is the dashboard's word for it).
EPISODE_METRICS = {
    "spl": "spl", "success": "success", "sr": "success", "sna": "sna", "softspl": "softspl",
    "distance_to_goal": "distance_to_goal", "geodesic_distance": "geodesic_distance",
    "num_steps": "num_steps", "num_action": "num_action", "collisions": "collisions",
}  # fmt: skip


def _shown(key: Any) -> str:
    text = str(key)
    return repr(text) if len(text) <= 60 else repr(text[:60] + "...") + f" ({len(text):,} chars)"


def init(
    name: str,
    config: dict | None = None,
    tags: list[str] | tuple[str, ...] = (),
    notes: str = "",
    url: str | None = None,
    token: str | None = None,
    key: str | None = None,
    spool: str | os.PathLike | None = None,
) -> Run:
    """Start tracking a run: on the server at ``url`` (else $AVNAV_URL; ``token`` else
    $AVNAV_TOKEN), or without one in the local database. ``key`` names the run for good (the
    same key continues the same run); ``spool`` is where it is kept until sent ($AVNAV_SPOOL,
    else ./avnav-spool)."""
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        raise ValueError(f"name: {_shown(name)} must be a text of 1 to 200 characters")
    config = dict(config or {})
    for k, v in config.items():
        config[k] = to_json(v)
    try:  # what the store keeps of it: JSON, without NaN or infinity
        json.dumps(config, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"config: {exc} (give numbers, texts, lists or dicts of them)") from None
    key = key or uuid.uuid4().hex
    spec = {"key": key, "name": name, "config": config, "tags": list(tags), "notes": notes,
            "source": "client"}  # fmt: skip
    return Run(spec, transport(url, token), Path(spool) if spool else default_root())


class Run:
    """A run being logged. Use ``log``, ``log_episode`` and ``finish`` (or ``with``)."""

    def __init__(self, spec: dict, transport, spool_root: Path):
        self.key = spec["key"]
        self.name = spec["name"]
        self._spool = Spool.create(Path(spool_root) / self.key, spec)
        if not self._spool.hold():
            raise RuntimeError(f"run key {self.key!r}: its spool {self._spool.folder} is in use "
                               "by another process (a live run, or avnav sync)")  # fmt: skip
        owner = f"client:{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._sender = Sender(self._spool, transport, owner)
        self._lock = threading.Lock()
        self._points: list[tuple] = []
        self._episodes: list[dict] = []
        self._plans: list[dict] = []
        self._planned: set[str] = set()
        self._last: dict[str, int] = {}  # key -> its last step
        self._warned: set[tuple[str, str]] = set()
        self._step = 0
        self._ending: dict | None = None
        self._done = threading.Event()
        self._wake = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="avnav-sender", daemon=True)
        self._thread.start()
        atexit.register(self._at_exit)
        self._hook = sys.excepthook
        sys.excepthook = self._excepthook

    # ---- what a script calls ---------------------------------------------------------------

    @property
    def id(self) -> int | None:
        """The run's id in the store (None until it could be reached)."""
        return self._sender.run_id

    @property
    def cancel_requested(self) -> bool:
        """The dashboard asked this run to stop (known within a few seconds of the click)."""
        return self._sender.cancel_requested

    @property
    def spool_folder(self) -> Path:
        return self._spool.folder

    def log(self, values: dict[str, float], step: int) -> None:
        """Values of any metric keys at ``step`` (frames, updates: the script's own count).
        A NaN or infinite value, or a step before the key's last one, is skipped with a
        warning; a key that is no text of 1 to 100 characters is an error."""
        step = operator.index(step)
        if step < 0:
            raise ValueError(f"step {step}: steps count from 0")
        now = time.time()
        rows = []
        for k, v in values.items():
            if type(k) is not str or not 0 < len(k) <= MAX_KEY:
                raise ValueError(f"metric key {_shown(k)}: a key is a text of 1 to 100 characters")
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise TypeError(
                    f"metric {k!r} at step {step}: {_shown(v)} is not a number"
                ) from None
            last = self._last.get(k, -1)
            if step <= last or not math.isfinite(v):
                self._skip(k, step, v, last)
                continue
            self._last[k] = step
            rows.append((k, step, v, now))  # a tuple of numbers: the GC leaves it alone
        with self._lock:
            self._points += rows
            self._step = max(self._step, step)

    def _skip(self, key: str, step: int, value: float, last: int) -> None:
        if not math.isfinite(value):
            why = f"value {value} at step {step} is not finite"
        elif step == last:
            why = f"step {step} was logged already (the first value stays)"
        else:
            why = f"step {step} goes back (its last step was {last})"
        if (key, why.split()[0]) not in self._warned:  # once per key and kind
            self._warned.add((key, why.split()[0]))
            warnings.warn(f"avnav: metric {key!r}: {why}: skipped", stacklevel=3)

    def log_episode(
        self,
        split: str,
        episode_id: str,
        metrics: dict[str, float],
        scene: str = "",
        trajectory=None,
        goal=None,
        floor_plan: dict | None = None,
        sound: str = "",
        step: int | None = None,
        shortest_path=None,
        checkpoint: int | None = None,
    ) -> None:
        """One evaluated episode: ``metrics`` holds at least spl and success (also sna,
        softspl, distance_to_goal, num_steps, ...); ``trajectory`` [(x, y, heading_deg), ...];
        ``goal`` (x, y); ``floor_plan`` of ``scene`` once: {"grid": 2-D 0/1 array (1:
        occupied, row 0 at the lowest y), "cell": metres, "origin": (x, y)} or {"image": a PIL
        image or PNG bytes (dark: occupied), "bounds": (x0, y0, x1, y1)}. ``checkpoint``: the
        step of the weights this evaluation scored, the same for all its episodes (an episode
        is kept once per split, id and checkpoint; Table 1 reads the latest checkpoint's).
        A value that is not a finite number is an error (ValueError), raised here."""
        unknown = sorted(set(metrics) - set(EPISODE_METRICS))
        if unknown:
            raise ValueError(f"episode {episode_id!r}: unknown metrics {unknown} "
                             f"(known: {', '.join(EPISODE_METRICS)})")  # fmt: skip
        episode = {EPISODE_METRICS[k]: to_json(v) for k, v in metrics.items()}
        episode.update(split=split, episode_id=str(episode_id), scene_id=scene, sound=sound)
        if trajectory is not None:
            episode["trajectory"] = to_json([to_json(p) for p in trajectory])
        path = (
            shortest_path if shortest_path is not None else ([goal] if goal is not None else None)
        )
        if path is not None:
            episode["shortest_path"] = [list(to_json(p))[:2] for p in path]
        if checkpoint is not None:
            episode["checkpoint_update"] = operator.index(checkpoint)
        plan = _floor_plan(floor_plan, scene) if floor_plan is not None else None
        try:  # here, not in the background: a NaN would cost the whole flush there
            json.dumps([episode, plan], allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"episode {episode_id!r}: {exc} (numbers must be finite)") from None
        with self._lock:
            episode["update"] = self._step if step is None else operator.index(step)
            self._episodes.append(episode)
            if plan is not None and scene not in self._planned:
                self._planned.add(scene)
                self._plans.append(plan)

    def finish(self, status: str = "finished", error: str | None = None, timeout: float = 30.0):
        """End the run (finished, failed with ``error``, or cancelled) and wait up to
        ``timeout`` s for the store to have everything; what it could not get stays in the spool
        for ``avnav sync``."""
        if status not in ("finished", "failed", "cancelled"):
            raise ValueError(f"status {status!r}: finished, failed or cancelled")
        with self._lock:
            if self._ending is not None:
                return
            self._ending = {"status": status, "error": error}
        self._wake.set()
        self._done.wait(timeout)
        self._stop_thread()
        if sys.excepthook == self._excepthook:  # another run's hook, set since, stays
            sys.excepthook = self._hook
        if self._sender.finished and self._spool.pending_bytes() == 0:
            self._spool.close()
            shutil.rmtree(self._spool.folder, ignore_errors=True)
            with contextlib.suppress(OSError):  # the spool root, once nothing is left in it
                self._spool.folder.parent.rmdir()
        else:
            warn(f"run {self.name!r}: the store ({self._sender.transport.describe()}) could not be"
                 f" reached; what it lacks is in {self._spool.folder}: send it with "
                 f"`avnav sync {self._spool.folder}`")  # fmt: skip

    def __enter__(self) -> Run:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.finish()
        elif issubclass(kind, KeyboardInterrupt):
            self.finish("cancelled", "stopped by Ctrl-C")
        else:
            self.finish("failed", f"{kind.__name__}: {value}")

    # ---- the background thread -------------------------------------------------------------

    def _take(self) -> tuple[dict | None, dict | None]:
        with self._lock:
            record = None
            if self._points or self._episodes or self._plans:
                record = {"points": self._points, "episodes": self._episodes,
                          "floor_plans": self._plans}  # fmt: skip
                self._points, self._episodes, self._plans = [], [], []
            return record, self._ending

    def _loop(self) -> None:
        backoff, retry_at, beat_at, ended = 1.0, 0.0, 0.0, False
        while True:
            self._wake.wait(FLUSH_SECONDS)
            self._wake.clear()
            record, ending = self._take()
            try:
                if record is not None:
                    self._spool.append(record)
                if ending is not None and not ended:
                    self._spool.append({"finish": ending})
                    ended = True
            except Exception as exc:  # a full disk: said, kept in memory, written next time
                self._note(f"cannot write the spool {self._spool.folder}: {exc}")
                if record is not None:
                    self._put_back(record)
            now = time.monotonic()
            if now >= retry_at and not self._sender.gone:
                try:
                    sent = self._sender.send()
                    if not sent and now >= beat_at and not ended:
                        self._sender.heartbeat()
                    if sent or now >= beat_at:
                        beat_at = now + HEARTBEAT_SECONDS
                    backoff = 1.0
                except Unreachable as exc:
                    self._note(str(exc))
                    retry_at, backoff = now + backoff, min(MAX_BACKOFF, backoff * 2)
                except Refused as exc:  # e.g. a wrong token: said; the spool keeps everything
                    self._note(str(exc))
                    retry_at, backoff = now + MAX_BACKOFF, MAX_BACKOFF
                except Exception as exc:  # anything else: said; the thread (and spool) go on
                    self._note(f"sending failed ({type(exc).__name__}: {exc})")
                    retry_at, backoff = now + MAX_BACKOFF, MAX_BACKOFF
            if ended and (self._sender.finished or self._sender.gone):
                self._done.set()
            if self._stopping:
                return

    _stopping = False
    _noted: str | None = None

    def _put_back(self, record: dict) -> None:
        """A record the spool could not take, back in front of what was logged since."""
        with self._lock:
            self._points = list(record["points"]) + self._points
            self._episodes = list(record["episodes"]) + self._episodes
            self._plans = list(record["floor_plans"]) + self._plans

    def _note(self, text: str) -> None:
        if text != self._noted:  # each new problem once, not every retry
            self._noted = text
            warn(f"run {self.name!r}: {text} (logging goes on into {self._spool.folder})")

    def _stop_thread(self) -> None:
        self._stopping = True
        self._wake.set()
        self._thread.join(10)

    def _excepthook(self, kind, value, tb) -> None:
        self._error = value
        self._hook(kind, value, tb)

    def _at_exit(self) -> None:
        """The script ended without finish(): finished, or failed with the exception that
        ended it."""
        if self._ending is None:
            if self._error is not None:
                self.finish("failed", f"{type(self._error).__name__}: {self._error}", timeout=10)
            else:
                self.finish(timeout=10)


def _floor_plan(plan: dict, scene: str) -> dict:
    """A floor plan as the store takes it: arrays as lists, an image as base64 PNG."""
    if not scene:
        raise ValueError("floor_plan: give the episode's scene, whose plan it is")
    if not re.fullmatch(r"[\w.-]{1,128}", scene):
        raise ValueError(f"floor_plan: scene {_shown(scene)} must be 1 to 128 letters, digits, "
                         "'_', '.' or '-' to carry a floor plan")  # fmt: skip
    out = {k: to_json(v) for k, v in plan.items() if k != "image"}
    if "image" in plan:
        image = plan["image"]
        if hasattr(image, "save"):  # a PIL image
            buffer = io.BytesIO()
            image.save(buffer, format="PNG")
            image = buffer.getvalue()
        if isinstance(image, str | os.PathLike) and Path(image).is_file():
            image = Path(image).read_bytes()
        out["image"] = base64.b64encode(bytes(image)).decode()
    return {"scene_id": scene, "plan": out}
