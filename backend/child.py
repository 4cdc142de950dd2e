"""One claimed run in its own process: ``python -m backend.child RUN_ID`` (started by a worker).

The child trains with the database, JSONL and Rerun sinks, sends a heartbeat every few seconds
from a thread (so a long evaluation does not look like a dead worker), stops at the next step
when the run is cancelled or the worker is told to stop (SIGTERM), and records how the attempt
ended: finished, cancelled, failed (with the error), or queued again to resume elsewhere.
It dies with its worker (PR_SET_PDEATHSIG), so a killed worker leaves no orphan behind.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

import torch

from trainer.checkpoint import newest_good_checkpoint
from trainer.config import make_config
from trainer.console_sink import ConsoleSink
from trainer.files import RunFault
from trainer.rerun_sink import RerunSink
from trainer.system_metrics import machine_record
from trainer.tracking import FanOut, JsonlSink
from trainer.train import effective_config, say_on_stderr, train

from .db import StoreError
from .db_sink import DBSink
from .executors import LOG_TAIL
from .settings import load_settings
from .store import Store


def resume_point(store: Store, run_id: int, out: Path) -> Path | None:
    """The run folder's newest checkpoint that loads, of those the database has recorded (its
    points are all stored): at or before the latest recorded. The ones after it that are gone
    or damaged are passed over (a damaged one is said in the run's log); None: none is left,
    and the run starts again as one that never checkpointed."""
    latest = store.latest_checkpoint(run_id)
    if latest is None:
        return None
    if not Path(latest.path).is_file():
        say_on_stderr(f"checkpoint {latest.path} is gone: skipped")
    found = newest_good_checkpoint(out, latest.update, say_on_stderr)
    if found is None:
        say_on_stderr(f"no checkpoint of update {latest.update} or before loads: starting over")
        return None
    return found[0]


def failure_text(exc: BaseException) -> str:
    """What a failed run records: the one line of a fault that says what it is (a full disk,
    the run folder removed, a database that cannot be written), else the traceback."""
    if isinstance(exc, RunFault | StoreError):
        return str(exc)
    return "".join(traceback.format_exception(exc))


def record_failure(store: Store, run_id: int, text: str, trained_seconds: float) -> None:
    """Mark the run failed; if the database cannot take even that, the worker does once it
    can (it finds the run still running, and the reason at the end of this log)."""
    try:
        store.finish(run_id, "failed", error=text[-LOG_TAIL:], trained_seconds=trained_seconds)
    except StoreError as exc:
        print(f"(the failure could not be recorded: {exc})", file=sys.stderr, flush=True)


def main(run_id: int) -> int:
    settings = load_settings()
    store = Store(settings.database_url)
    worker_id = os.environ["AVNAV_WORKER_ID"]
    run = store.get_run(run_id)
    # The seconds the run has trained: its earlier attempts' and this one's so far.
    began, before = time.monotonic(), run.trained_seconds or 0.0

    def trained() -> float:
        return before + time.monotonic() - began

    config = make_config(run.config)
    threads = int(os.environ.get("AVNAV_TORCH_THREADS", "0"))
    if not config.torch_threads and threads:
        torch.set_num_threads(threads)
    out = Path(run.run_dir)
    stop = threading.Event()
    why = {"reason": None}

    def request_stop(reason: str) -> None:
        why["reason"] = why["reason"] or reason
        stop.set()

    signal.signal(signal.SIGTERM, lambda *_: request_stop("requeue"))
    signal.signal(signal.SIGINT, lambda *_: request_stop("requeue"))

    def heartbeat() -> None:
        while not stop.wait(settings.heartbeat_interval):
            if not store.heartbeat(run_id, worker_id, trained_seconds=trained()):
                request_stop("lost")  # re-queued or taken over: this attempt must end
            elif store.cancel_requested(run_id):
                request_stop("cancel")

    threading.Thread(target=heartbeat, daemon=True).start()
    db = DBSink(store, run_id, worker_id)
    rerun = RerunSink(out, dataset=config.dataset, run_name=run.name)
    # The console sink writes the run's log for people (stdout: the run folder's worker.log).
    tracker = FanOut(JsonlSink(out), db, rerun, ConsoleSink())
    try:
        resume = resume_point(store, run_id, out)
        config = effective_config(config, resume)
        store.record_config(run_id, worker_id, config, machine=machine_record())
        result = train(
            config,
            out,
            tracker,
            resume=resume or False,
            should_stop=lambda: stop.is_set() or db.lost,
        )
    except BaseException as exc:  # the run failed: record why first, whatever it was
        text = failure_text(exc)
        print(text, file=sys.stderr, flush=True)  # the run's log shows it in full
        try:  # closing can fail too (an unwritable run folder): it must not hide the cause
            tracker.close()
        except Exception as closing:
            text += f"\n(closing the run's sinks also failed: {type(closing).__name__}: {closing})"
        if why["reason"] != "lost" and not db.lost:  # a lost run is another attempt's now
            record_failure(store, run_id, text, trained())
        return 1
    tracker.close()
    stop.set()
    if db.lost or why["reason"] == "lost":
        return 0  # another attempt owns the run now; it records the outcome
    progress = {
        "update": result.update,
        "env_steps": result.env_steps,
        "trained_seconds": trained(),
    }
    if result.status == "finished":
        store.finish(run_id, "finished", progress=1.0, **progress)
    elif why["reason"] == "cancel" or store.cancel_requested(run_id):
        # A cancel wins over a re-queue: the worker may pass it on as a stop (SIGTERM).
        store.finish(run_id, "cancelled", **progress)
    elif why["reason"] == "requeue":
        store.finish(run_id, "queued", **progress)
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1])))
