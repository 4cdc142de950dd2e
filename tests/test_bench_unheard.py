"""benchmarks/bench_unheard.py keeps working (issue 41's end-to-end comparison). Its own file,
so that pytest-xdist runs it beside test_benchmarks.py instead of after it."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_unheard  # noqa: E402


def test_bench_unheard_trains_both_trees_alternately_and_heard_warm(tmp_path):
    """Issue 41's end-to-end comparison, on the smoke preset with HEAD as the old tree: one row
    per tree and repetition in alternating order, this tree's simulator share, heard warm."""
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout: the script compares two revisions of one")
    out = tmp_path / "unheard.json"
    args = ["--old", "HEAD", "--reps", "1", "--updates", "1", "--preset", "smoke"]
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_unheard.py", *args, "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={**os.environ, "AVNAV_SIM_THREADS": "1"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(out.read_text())
    rows = result["rows"]
    assert [(row["tree"], row["sounds"], row["seed"]) for row in rows] == [
        ("before", "unheard", 0), ("now", "unheard", 0), ("now", "heard", 0),
    ]  # fmt: skip
    # Later repetitions alternate which tree goes first (seed r in repetition r).
    assert [bench_unheard.in_turn(r, ["before", "now"]) for r in range(3)] == [
        ["before", "now"], ["now", "before"], ["before", "now"],
    ]  # fmt: skip
    assert all(row["fps"] > 0 for row in rows)
    shares = [r["sim_share"] for r in rows if r["tree"] == "now" and r["sounds"] == "unheard"]
    assert all(0 <= share <= 1 for share in shares), shares
    # (a warm heard smoke update can end within the 0.05 s sampling interval: no share then)
    assert rows[2]["sim_share"] is None or 0 <= rows[2]["sim_share"] <= 1
    summary = result["summary"]
    assert summary["speed_up_per_rep"] == pytest.approx([rows[1]["fps"] / rows[0]["fps"]])
    assert summary["unheard_over_heard"] == pytest.approx(rows[1]["fps"] / rows[2]["fps"])
    assert result["machine"]["cores"] == os.cpu_count()
    listed = subprocess.run(["git", "worktree", "list"], cwd=ROOT, capture_output=True, text=True)
    assert result["old_tree"] not in listed.stdout  # the old tree's worktree is gone again
    assert not Path(result["old_tree"]).parent.exists()
    # A revision that is not one: one line saying so.
    r = subprocess.run(
        [sys.executable, "benchmarks/bench_unheard.py", "--old", "no-such-rev"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 1 and "cannot check out --old 'no-such-rev'" in r.stderr
    assert "Traceback" not in r.stderr
