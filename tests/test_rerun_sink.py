"""The Rerun sink: what lands in recording.rrd, read back with ``rr.chunk.RrdReader``."""

import json
import os
import signal
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from conftest import make_record

from trainer.rerun_sink import RerunSink
from trainer.sim import resolve_dataset
from trainer.tracking import EpisodeRecord, FanOut, JsonlSink

REPO = Path(__file__).resolve().parents[1]
SCENE = "tiny-004"


@pytest.fixture(autouse=True)
def strict_rerun():
    # Rerun only warns about data it cannot log; make such a bug fail the test instead.
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def make_episode(episode_id: str, hops: int = 6, frames: bool = False) -> EpisodeRecord:
    """An episode on tiny-004 that walks the oracle's path from node 0 ``hops`` nodes far."""
    graph = resolve_dataset("tiny").scene(SCENE).graph
    goal = int(np.flatnonzero(graph.hops[0] == hops)[0])
    nodes = graph.shortest_path(0, 0, goal)
    best = [tuple(graph.positions[n]) for n in nodes]
    # Turn in place once (a repeated position) to check repeats do not break the path.
    trajectory = [(*best[0], 0.0), (*best[0], 90.0)] + [(*p, 90.0) for p in best[1:]]
    steps = len(trajectory)
    obs = None
    if frames:
        rng = np.random.default_rng(0)
        obs = [
            {
                "depth": np.full((128, 128, 1), 0.1 * (k + 1) / steps, np.float32),
                "rgb": rng.integers(0, 255, (128, 128, 3), dtype=np.uint8),
                "spectrogram": rng.random((65, 26, 2), dtype=np.float32),
            }
            for k in range(steps)
        ]
    return make_record(
        episode_id=episode_id,
        scene_id=SCENE,
        success=1.0,
        spl=0.83,
        sna=0.61,
        softspl=0.9,
        num_steps=steps - 1,
        num_action=steps - 1,
        geodesic_distance=graph.geodesic(0, goal),
        trajectory=trajectory,
        shortest_path=best,
        frames=obs,
    )


def read_chunks(path: Path) -> dict[str, list]:
    """Chunks per entity path. ``store()`` needs the footer, so this also checks the file was
    finished properly."""
    reader = rr.chunk.RrdReader(path)
    out = defaultdict(list)
    for chunk in reader.store().stream():
        out[chunk.entity_path].append(chunk)
    return out


def temporal_column(chunks: list, column: str) -> dict[str, list]:
    """``update``, ``env_steps`` and the values of ``column`` over the temporal chunks."""
    rows = defaultdict(list)
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch().to_pydict()
        for name in ("update", "env_steps", "episode_step"):
            rows[name] += batch.get(name, [None] * chunk.num_rows)
        rows[column] += batch[column]
    return rows


def blueprint_origins(path: Path) -> list[set[str]]:
    """The view origins of each blueprint sent to the file."""
    reader = rr.chunk.RrdReader(path)
    out = []
    for store in reader.blueprints():
        origins = set()
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:space_origin" in batch.schema.names:
                origins.update(*batch.column("ViewBlueprint:space_origin").to_pylist())
        out.append(origins)
    return out


def series(chunks: list) -> list[tuple[int, int, float]]:
    """(update, env_steps, value) rows of a scalar entity, sorted by update."""
    rows = temporal_column(chunks, "Scalars:scalars")
    columns = rows["update"], rows["env_steps"], rows["Scalars:scalars"]
    return sorted((u, s, v[0]) for u, s, v in zip(*columns, strict=True))


def test_scalars_maps_and_frames(tmp_path):
    sink = RerunSink(tmp_path, dataset="tiny", run_name="unit")
    beta_v = [0.5 + 0.04 * u for u in range(10)]
    for u in range(10):
        values = {
            "train/return": float(u),
            "fusion/beta_v": beta_v[u],
            "fusion/beta_a": 1 - beta_v[u],
        }
        sink.log_scalars(u, 128 * u, values)
    eval_eps = [make_episode("ep/0", frames=True), make_episode("ep/1", hops=4)]
    sink.log_episodes(9, 128 * 9, "eval", eval_eps)
    sink.log_episodes(9, 128 * 9, "train", [make_episode("t3", hops=3), make_episode("t5", hops=5)])
    sink.log_checkpoint(9, 128 * 9, "ckpt/9.pt", {"val/spl": 0.83})
    sink.set_status("finished", progress=1.0)
    sink.close()

    chunks = read_chunks(tmp_path / "recording.rrd")
    assert series(chunks["/fusion/beta_v"]) == [(u, 128 * u, beta_v[u]) for u in range(10)]
    names = [c.to_record_batch().to_pydict() for c in chunks["/fusion/beta_v"] if c.is_static]
    assert names and names[0]["SeriesLines:names"] == [["beta_v"]]
    assert [r[0] for r in series(chunks["/train/return"])] == list(range(10))

    # The eval map: image, the agent's path as one coloured segment per move, the shortest path.
    base = "/eval/episodes/ep\\/0"  # "/" in an episode id is escaped, not a path separator
    image = temporal_column(chunks[f"{base}/map/image"], "Image:buffer")
    assert image["update"] == [9]
    path = temporal_column(chunks[f"{base}/map/path"], "LineStrips2D:strips")
    strips = path["LineStrips2D:strips"][0]
    moves = len(eval_eps[0].shortest_path) - 1
    assert len(strips) == moves and all(len(s) == 2 for s in strips)
    colours = temporal_column(chunks[f"{base}/map/path"], "LineStrips2D:colors")[
        "LineStrips2D:colors"
    ]
    assert len(set(colours[0])) == moves  # dark -> light over time
    assert f"{base}/map/shortest" in chunks and "/eval/episodes/ep1/map/image" not in chunks
    assert "/eval/episodes/ep\\/1/map/path" in chunks
    outcome = temporal_column(chunks[f"{base}/outcome"], "TextLog:text")["TextLog:text"]
    assert outcome == [["SPL 0.83 SR 1 SNA 0.61"]]

    # Frames: one depth image per step on episode_step, with 0.1 stored units to the metre.
    depth = temporal_column(chunks[f"{base}/depth"], "DepthImage:meter")
    steps = len(eval_eps[0].frames)
    assert sorted(depth["episode_step"]) == list(range(steps))
    assert depth["DepthImage:meter"][0] == [pytest.approx(0.1)]
    for part in ("rgb", "spectrogram/left", "spectrogram/right", "map/agent"):
        rows = temporal_column(chunks[f"{base}/{part}"], "update")
        assert sorted(rows["episode_step"]) == list(range(steps)), part
    assert "/eval/episodes/ep\\/1/depth" not in chunks  # no frames recorded for it
    # Nothing after the frames carries an episode step.
    assert temporal_column(chunks["/checkpoints"], "TextLog:text")["episode_step"] == [None]

    # Training: only the most recent episode of the sample is drawn.
    train = temporal_column(chunks["/train/map/outcome"], "TextLog:text")["TextLog:text"]
    assert len(train) == 1 and train[0][0].startswith("t5 ")

    # A blueprint went out at start, and again once the first eval episode (with frames) came.
    views = blueprint_origins(tmp_path / "recording.rrd")
    assert any({"/fusion", "/eval/episodes", "/val", "/train", "/loss"} <= v for v in views)
    assert any({"/fusion", f"{base}/map", f"{base}/depth", f"{base}/rgb"} <= v for v in views)


def test_map_and_frame_quotas(tmp_path):
    sink = RerunSink(tmp_path, dataset="tiny", max_eval_maps=1, max_frame_episodes=1)
    eps = [make_episode("a"), make_episode("b", frames=True), make_episode("c", frames=True)]
    sink.log_episodes(3, 300, "eval", eps)
    sink.close()
    chunks = read_chunks(tmp_path / "recording.rrd")
    # "a" is within the map quota; "b" is past it but carries the first frames, so its agent
    # needs its map; "c" has frames past the frame quota and gets neither.
    assert {e for e in chunks if e.endswith("/map/image")} == {
        "/eval/episodes/a/map/image",
        "/eval/episodes/b/map/image",
    }
    assert "/eval/episodes/b/depth" in chunks and "/eval/episodes/c/depth" not in chunks


CHILD = """
import os, signal, sys
sys.path[:0] = [{repo!r}, os.path.join({repo!r}, "tests")]  # conftest.make_record
import rerun as rr
rr.set_strict_mode(True)
from tests.test_rerun_sink import make_episode
from trainer.rerun_sink import RerunSink
from trainer.tracking import FanOut, JsonlSink
d = {out!r}
sink = RerunSink(d, dataset="tiny")
tracker = FanOut(JsonlSink(d), sink)
for u in range(10):
    tracker.log_scalars(u, 100 * u, {{"train/return": float(u), "fusion/beta_v": 0.5}})
    if u in (4, 8):
        tracker.log_episodes(u, 100 * u, "eval", [make_episode("e0", hops=u)])
        tracker.log_episodes(u, 100 * u, "train", [make_episode("t", hops=u - 1)])
        tracker.log_checkpoint(u, 100 * u, f"ckpt/{{u}}.pt", {{"val/spl": 0.5}})
sink.flush()  # what the periodic flush (every FLUSH_SECONDS) would have written by now
os.kill(os.getpid(), signal.SIGKILL)  # no close(): the file is left without its footer
"""


def test_resume_after_kill_rebuilds_the_recording(tmp_path):
    script = CHILD.format(repo=str(REPO), out=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=os.environ, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    rrd = tmp_path / "recording.rrd"
    # The flushes made it to disk: everything up to the kill is readable (without a footer).
    killed = defaultdict(list)
    with pytest.warns(Warning, match="no footer"):
        reader = rr.chunk.RrdReader(rrd)
    for chunk in reader.stream():
        killed[chunk.entity_path].append(chunk)
    assert [r[0] for r in series(killed["/train/return"])] == list(range(10))
    # Tear the last frame as a kill in the middle of a write would.
    rrd.write_bytes(rrd.read_bytes()[:-25])
    assert len(json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[-1])) == 4

    jsonl, sink = JsonlSink(tmp_path), RerunSink(tmp_path, dataset="tiny")
    tracker = FanOut(jsonl, sink)
    tracker.resume_from(5)
    for u in range(6, 9):
        tracker.log_scalars(u, 100 * u, {"train/return": float(u), "fusion/beta_v": 0.5})
    tracker.close()

    chunks = read_chunks(rrd)
    assert series(chunks["/train/return"]) == [(u, 100 * u, float(u)) for u in range(9)]
    assert [r[0] for r in series(chunks["/fusion/beta_v"])] == list(range(9))
    # The eval and train maps of update 4 are back; those of update 8 (after 5) are gone.
    assert temporal_column(chunks["/eval/episodes/e0/map/path"], "LineStrips2D:strips")[
        "update"
    ] == [4]
    assert temporal_column(chunks["/train/map/path"], "LineStrips2D:strips")["update"] == [4]
    assert temporal_column(chunks["/checkpoints"], "TextLog:text")["update"] == [4]
    recordings = rr.chunk.RrdReader(rrd).recordings()
    assert [r.recording_id for r in recordings] == [sink.recording_id]


def test_rebuild_keeps_a_thousand_lines(tmp_path):
    jsonl = JsonlSink(tmp_path)
    for u in range(1000):
        jsonl.log_scalars(
            u, 64 * u, {k: u / 1000 for k in ("train/return", "val/spl", "loss/value")}
        )
    tracker = FanOut(jsonl, RerunSink(tmp_path, dataset="tiny"))
    tracker.resume_from(899)
    tracker.close()
    chunks = read_chunks(tmp_path / "recording.rrd")
    for key in ("train/return", "val/spl", "loss/value"):
        assert series(chunks[f"/{key}"]) == [(u, 64 * u, u / 1000) for u in range(900)]


def test_resume_in_the_same_process_drops_what_came_after(tmp_path):
    # A rewind without a restart (e.g. back to a checkpoint after a diverged update).
    tracker = FanOut(JsonlSink(tmp_path), RerunSink(tmp_path, dataset="tiny"))
    for u in range(20):
        tracker.log_scalars(u, 10 * u, {"train/return": float(u)})
    tracker.resume_from(11)
    for u in range(12, 15):
        tracker.log_scalars(u, 10 * u, {"train/return": -float(u)})
    tracker.close()
    chunks = read_chunks(tmp_path / "recording.rrd")
    expected = [(u, 10 * u, float(u)) for u in range(12)] + [(u, 10 * u, -u) for u in range(12, 15)]
    assert series(chunks["/train/return"]) == expected
