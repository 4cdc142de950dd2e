"""The run's log for people (trainer/console_sink.py): one line per phase, evaluation,
checkpoint and end, a training summary at most every ``summary_seconds``."""

import io
import re

from trainer.console_sink import ConsoleSink


def test_lines_say_what_the_run_did_without_repeating_counters():
    out = io.StringIO()
    sink = ConsoleSink(out, summary_seconds=3600)
    sink.set_status("running", phase="building scenes, episodes and the networks")
    sink.resume_from(0)  # a fresh run
    sink.set_status("running", phase="training", progress=0.1)
    train = {"train/spl": 0.4155, "train/success": 0.62, "train/return": 3.5, "perf/fps": 151.2}
    sink.log_scalars(1, 160, train)
    sink.log_scalars(2, 320, train)  # within summary_seconds: no second summary
    for done in (120, 240, 500):
        sink.set_status(
            "running", phase="val check of update 2", episodes_done=done, episodes_total=500
        )
    sink.log_scalars(2, 320, {"val/spl": 0.344, "val/sr": 0.526, "val/sna": 0.2})
    sink.log_checkpoint(2, 320, "ckpt_2.pt", {})
    sink.resume_from(2)
    sink.set_status("failed", error="Traceback ...\nRuntimeError: NaN logits\n")
    lines = out.getvalue().splitlines()
    assert all(re.match(r"\d\d:\d\d:\d\d ", line) for line in lines)
    assert [line[9:] for line in lines] == [
        "building scenes, episodes and the networks",
        "training",
        "update 1 (160 frames): SPL 41.5 % · SR 62.0 % · return 3.50 · 151 frames/s",
        "val check of update 2",
        "val at update 2: SPL 34.4 · SR 52.6 · SNA 20.0 %",
        "checkpoint at update 2",
        "resuming from the checkpoint at update 2",
        "failed: RuntimeError: NaN logits",
    ]
