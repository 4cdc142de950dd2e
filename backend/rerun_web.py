"""'Open in Rerun': the web viewer bundled with the rerun-sdk wheel, serving one recording.

``rerun --serve-web FILE`` hosts a gRPC server with the file and a web viewer of exactly the
SDK's version (the npm viewer lags behind and cannot read newer recordings). Both listen on
127.0.0.1 only. One process per recording, at most ``MAX_OPEN`` at a time (the oldest goes).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

MAX_OPEN = 4
START_TIMEOUT = 30.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def rerun_executable() -> str:
    """The ``rerun`` CLI next to this interpreter (the wheel installs it), else on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        raise RuntimeError("the `rerun` command of rerun-sdk is not installed")
    return found


def _signal_group(process: subprocess.Popen, sig: int) -> bool:
    """Signal the process group; False once nothing of it is left."""
    try:
        os.killpg(process.pid, sig)
        return True
    except ProcessLookupError:
        return False


class RerunViewers:
    def __init__(self):
        self._open: dict[Path, tuple[subprocess.Popen, str]] = {}
        self._lock = threading.Lock()

    def open(self, recording: Path) -> str:
        """Serve ``recording``; returns the web viewer's URL (already listening)."""
        with self._lock:
            known = self._open.get(recording)
            if known is not None and known[0].poll() is None:
                return known[1]
            while len(self._open) >= MAX_OPEN:
                oldest = next(iter(self._open))
                self._close(oldest)
            grpc, web = _free_port(), _free_port()
            process = subprocess.Popen(
                [rerun_executable(), "--serve-web", str(recording), "--bind", "127.0.0.1",
                 "--port", str(grpc), "--web-viewer-port", str(web)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True,  # the `rerun` script runs the viewer binary as a child
            )  # fmt: skip
            deadline = time.monotonic() + START_TIMEOUT
            while not (_listening(web) and _listening(grpc)):
                if process.poll() is not None or time.monotonic() > deadline:
                    _signal_group(process, signal.SIGKILL)
                    raise RuntimeError("the Rerun web viewer did not start")
                time.sleep(0.1)
            url = f"http://127.0.0.1:{web}/?url=" + quote(
                f"rerun+http://127.0.0.1:{grpc}/proxy", safe=""
            )
            self._open[recording] = (process, url)
            return url

    def _close(self, recording: Path) -> None:
        process, _ = self._open.pop(recording)
        _signal_group(process, signal.SIGTERM)
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        _signal_group(process, signal.SIGKILL)  # whatever of the group is left
        deadline = time.monotonic() + 5
        while _signal_group(process, 0) and time.monotonic() < deadline:
            time.sleep(0.05)  # until the viewer binary is gone and its ports are free

    def close_all(self) -> None:
        with self._lock:
            for recording in list(self._open):
                self._close(recording)
