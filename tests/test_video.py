"""Episode videos (backend/video.py): the MP4 of a finished smoke run's episode read back with
PyAV (frames, size, the sound against the API's per-step WAVs), side by side with a baseline,
the silent GIF / WebP, bad input, and ``avnav export video``."""

import io
import wave
from pathlib import Path

import numpy as np
import pytest
from conftest import episode_row

av = pytest.importorskip("av")

FPS = 4  # steps per second (the default)
SHOTS = Path(__file__).resolve().parents[1] / "test-artifacts" / "screenshots"


def oracle_walk(episode_id: str) -> tuple[list, list]:
    """The trajectory (x, y, heading per step, start included) and shortest path of the
    shortest-path agent on tiny's val episode ``episode_id``."""
    from trainer.sim import AudioGoalEnv, oracle_action

    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    env.reset(options={"episode_id": episode_id})
    while True:
        _, _, terminated, truncated, info = env.step(oracle_action(env.core, 0))
        if terminated or truncated:
            return [list(p) for p in info["trajectory"]], [list(p) for p in info["shortest_path"]]


@pytest.fixture
def finished(store):
    """A finished CRFN smoke run that walked tiny's val episode 0 the shortest way, a finished
    concat one that first turned round on the spot (4 more steps), and a third that evaluated
    another episode only: (run, baseline, other, the first run's rows of episode 0 and of a
    training episode, the two walks)."""
    from trainer.presets import preset_config
    from trainer.sim import resolve_dataset

    ep = resolve_dataset("tiny").episodes("val", "heard")[0]
    path, best = oracle_walk(ep.episode_id)
    x, y, heading = path[0]
    turned = [[x, y, (heading + 90 * k) % 360] for k in range(4)] + path
    configs = [preset_config("smoke", fusion=f) for f in ("crfn", "concat", "concat")]
    run, baseline, other = store.create_runs(configs)
    common = {"scene_id": ep.scene_id, "shortest_path": best}
    store.add_episodes(run, [episode_row(ep.episode_id, 1.0, trajectory=path, **common)])
    store.add_episodes(run, [episode_row("train-3", 0.0, kind="train", trajectory=path, **common)])
    store.add_episodes(baseline, [episode_row(ep.episode_id, 0.6, trajectory=turned, **common)])
    store.add_episodes(other, [episode_row("1", 0.2, trajectory=path, **common)])
    for r in (run, baseline, other):
        store.finish(r, "finished")
    rows = [
        e.id
        for e in sorted(store_episodes(store, run), key=lambda e: e.kind)  # eval, then train
    ]
    return run, baseline, other, rows, path, turned


def store_episodes(store, run_id):
    from sqlalchemy import select

    from backend.models import Episode

    with store.read() as s:
        return list(s.scalars(select(Episode).where(Episode.run_id == run_id)))


def read_mp4(body: bytes) -> dict:
    """What PyAV reads in an MP4: its streams, its decoded frames (RGB) and sound (2, n)."""
    with av.open(io.BytesIO(body)) as c:
        info = {
            "streams": [(s.type, s.codec_context.name) for s in c.streams],
            "width": c.streams.video[0].width,
            "height": c.streams.video[0].height,
            "pix_fmt": c.streams.video[0].codec_context.pix_fmt,
            "rate": c.streams.audio[0].rate,
            "channels": c.streams.audio[0].codec_context.channels,
        }
        info["frames"] = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    with av.open(io.BytesIO(body)) as c:
        info["sound"] = np.concatenate([f.to_ndarray() for f in c.decode(audio=0)], axis=1)
    return info


def served_sound(client, run: int, row: int, steps: int) -> tuple[np.ndarray, int]:
    """The API's per-step WAVs, each cut to a step's 1/FPS s, one after the other (-1..1)."""
    clips, fs = [], None
    for t in range(steps):
        r = client.get(f"/api/runs/{run}/episodes/{row}/audio.wav", params={"t": t})
        assert r.status_code == 200
        with wave.open(io.BytesIO(r.content)) as w:
            fs = w.getframerate()
            pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").reshape(-1, 2).T
        clips.append(pcm[:, : fs // FPS] / 32768.0)
    return np.concatenate(clips, axis=1), fs


def aligned(decoded: np.ndarray, want: np.ndarray) -> np.ndarray:
    """``decoded`` shifted by the lag (the AAC encoder's priming, at most 2 frames) that best
    matches ``want``, cut to its length."""
    best = max(
        range(0, 2049),
        key=lambda lag: float(np.sum(decoded[:, lag : lag + 8000] * want[:, :8000])),
    )
    out = decoded[:, best : best + want.shape[1]]
    assert out.shape == want.shape, (out.shape, want.shape, best)
    return out


def test_an_episode_s_mp4_has_a_frame_per_step_and_the_sound_the_api_serves(client, finished):
    from PIL import Image

    run, _, _, (row, _), path, _ = finished
    r = client.get(f"/api/runs/{run}/episodes/{row}/video.mp4")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/mp4"
    assert f"run{run}-episode0.mp4" in r.headers["content-disposition"]
    body = r.content
    assert body[4:8] == b"ftyp" and body.index(b"moov") < body.index(b"mdat")  # +faststart
    got = read_mp4(body)
    assert got["streams"] == [("video", "h264"), ("audio", "aac")]
    assert (got["width"], got["height"], got["pix_fmt"]) == (640, 360, "yuv420p")
    assert len(got["frames"]) == len(path) > 5
    # The view is the agent's depth frame of that step (frame.png's left square), scaled.
    for t in (0, len(path) - 1):
        png = client.get(f"/api/runs/{run}/episodes/{row}/frame.png", params={"t": t}).content
        depth = Image.open(io.BytesIO(png)).convert("RGB").crop((0, 0, 256, 256))
        want = np.asarray(depth.resize((320, 320)), dtype=float)
        seen = got["frames"][t][40:, :320].astype(float)
        assert np.abs(seen - want).mean() < 6, t
    first, last = (got["frames"][t][40:].astype(float) for t in (0, -1))
    assert np.abs(first[:, :320] - last[:, :320]).mean() > 5  # it walked: it sees another view
    # The map (right square) draws the path so far: the last frame has more of it.
    assert first[:, 320:].std() > 20 and np.abs(first[:, 320:] - last[:, 320:]).mean() > 0.5
    # Stereo, the episode's duration, the samples the API's WAVs hold (within AAC's error).
    want, fs = served_sound(client, run, row, len(path))
    assert got["channels"] == 2 and got["rate"] == fs
    assert abs(got["sound"].shape[1] - len(path) * fs / FPS) <= 2 * 1024
    sound = aligned(got["sound"], want)
    for ear in (0, 1):
        assert np.corrcoef(sound[ear], want[ear])[0, 1] > 0.99, ear
        rms = np.sqrt(np.mean((sound[ear] - want[ear]) ** 2)) / np.sqrt(np.mean(want[ear] ** 2))
        assert rms < 0.15, (ear, rms)


def test_side_by_side_with_the_baseline_s_walk_of_the_episode(client, finished):
    from PIL import Image

    run, baseline, _, (row, _), path, turned = finished
    r = client.get(
        f"/api/runs/{run}/episodes/{row}/video.mp4", params={"baseline": baseline, "fps": 2}
    )
    assert r.status_code == 200, r.text
    assert f"run{run}-vs-run{baseline}-episode0.mp4" in r.headers["content-disposition"]
    got = read_mp4(r.content)
    assert (got["width"], got["height"]) == (1280, 360)
    assert len(got["frames"]) == len(turned) == len(path) + 4  # the longer walk's steps
    first, last = got["frames"][0].astype(float), got["frames"][-1].astype(float)
    SHOTS.mkdir(parents=True, exist_ok=True)  # a decoded frame, to look at
    Image.fromarray(got["frames"][len(path) // 2]).save(SHOTS / "video-frame.png")
    # Both panels are drawn: a view and a map on either side.
    for half in (first[40:, :640], first[40:, 640:]):
        assert half[:, :320].std() > 10 and half[:, 320:].std() > 20
    # The baseline turned round first: at step 0 both stand at the start, facing alike ...
    assert np.abs(first[40:, :320] - first[40:, 640:960]).mean() < 3
    # ... and at the end both are at the goal, the run's walk held on its last step.
    assert np.abs(got["frames"][len(path) - 1][40:, :640] - last[40:, :640]).mean() < 1
    # The sound is the run's, then silence while the baseline walks on.
    fs = got["rate"]
    sound = got["sound"]
    assert abs(sound.shape[1] - len(turned) * fs / 2) <= 2 * 1024
    tail = sound[:, -(3 * fs // 2) :]  # the last 3 steps, all after the run's end
    assert np.sqrt(np.mean(tail**2)) < 1e-3 < np.sqrt(np.mean(sound[:, : fs // 2] ** 2))


def test_side_by_side_plays_the_baseline_s_sound_when_asked(client, store, finished):
    """audio=baseline: the track is the baseline's walk (its WAVs, step by step, no silence:
    it is the longer walk), and the heard panel's title is marked, not the view."""
    run, baseline, _, (row, _), path, turned = finished
    url = f"/api/runs/{run}/episodes/{row}/video.mp4"
    ours = read_mp4(client.get(url, params={"baseline": baseline}).content)
    r = client.get(url, params={"baseline": baseline, "audio": "baseline"})
    assert r.status_code == 200, r.text
    theirs = read_mp4(r.content)
    (baseline_row,) = [e.id for e in store_episodes(store, baseline)]
    want, fs = served_sound(client, baseline, baseline_row, len(turned))
    sound = aligned(theirs["sound"], want)
    for ear in (0, 1):
        assert np.corrcoef(sound[ear], want[ear])[0, 1] > 0.99, ear
    run_sound, _ = served_sound(client, run, row, len(path))
    n = run_sound.shape[1]
    assert np.corrcoef(sound[0, :n], run_sound[0])[0, 1] < 0.9  # not the run's track
    # Only the titles differ: the note sign moves from the left panel's to the right one's.
    a, b = ours["frames"][0].astype(float), theirs["frames"][0].astype(float)
    assert np.abs(a[40:] - b[40:]).mean() < 1.5
    for side in (slice(0, 60), slice(640, 700)):
        assert np.abs(a[:40, side] - b[:40, side]).mean() > 3, side


@pytest.mark.parametrize("fmt", ["gif", "webp"])
def test_a_silent_animation_for_slides(client, finished, fmt):
    from PIL import Image

    run, baseline, _, (row, _), _, turned = finished
    r = client.get(
        f"/api/runs/{run}/episodes/{row}/video.{fmt}", params={"baseline": baseline, "fps": 5}
    )
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == f"image/{fmt}"
    img = Image.open(io.BytesIO(r.content))
    assert img.format == fmt.upper() and img.size == (1280, 360)
    img.load()  # a WebP says a frame's duration once it is read
    assert img.n_frames == len(turned) and img.info["duration"] == 200
    img.seek(img.n_frames - 1)
    assert np.asarray(img.convert("RGB"))[40:, 640:].std() > 20  # the baseline's side


def test_bad_requests_say_what_is_wrong(client, finished):
    run, baseline, other, (row, train_row), _, _ = finished
    url = f"/api/runs/{run}/episodes/{row}/video.mp4"
    cases = [
        (f"/api/runs/999/episodes/{row}/video.mp4", {}, 404, "run 999 does not exist"),
        (f"/api/runs/{run}/episodes/9999/video.mp4", {}, 404, "no episode row 9999"),
        (url, {"baseline": 999}, 404, "run 999 does not exist"),
        (url, {"baseline": other}, 409, f"run {other} has not evaluated episode 0 on val/heard"),
        (url, {"baseline": run}, 409, "another run"),
        (f"/api/runs/{run}/episodes/{train_row}/video.mp4", {}, 409, "training episode"),
        (url, {"fps": 0}, 422, "fps"),
        (url, {"fps": 31}, 422, "fps"),
        (url, {"fps": "fast"}, 422, "fps"),
        (url, {"view": "infrared"}, 422, "view"),
        (url, {"audio": "baseline"}, 422, "audio=baseline needs a baseline (baseline=RUN)"),
        (url, {"audio": "both", "baseline": baseline}, 422, "audio"),
        (f"/api/runs/{run}/episodes/{row}/video.avi", {}, 422, "fmt"),
        (f"/api/runs/{run}/episodes/-1/video.mp4", {}, 422, "row_id"),
    ]
    for path, params, status, text in cases:
        r = client.get(path, params=params)
        assert r.status_code == status, (path, params, r.status_code, r.text)
        assert text in r.json()["detail"], (path, params, r.json())


def test_the_cli_writes_the_video_with_a_progress_bar(client, finished, tmp_path, capsys):
    from backend.cli import main

    run, baseline, other, (row, _), path, _ = finished
    out = tmp_path / "ep.mp4"
    assert main(["export", "video", str(run), str(row), "--out", str(out), "--view", "rgb"]) == 0
    err = capsys.readouterr().err
    assert f"{len(path)}/{len(path)}" in err  # the bar reached the last step
    got = read_mp4(out.read_bytes())
    assert len(got["frames"]) == len(path) and got["width"] == 640
    view = got["frames"][0][40:, :320].astype(float)
    assert np.abs(view[..., 0] - view[..., 2]).mean() > 2  # RGB, not the grey depth
    gif = tmp_path / "ep.gif"
    argv = ["export", "video", str(run), str(row), "--baseline", str(baseline), "--out", str(gif)]
    assert main(argv) == 0 and gif.read_bytes()[:3] == b"GIF"
    assert main(["export", "video", str(run), str(row), "--out", str(tmp_path / "x.avi")]) == 2
    assert ".mp4, .gif or .webp" in capsys.readouterr().err
    assert main(["export", "video", str(run), str(row), "--baseline", str(other)]) == 2
    assert "has not evaluated episode 0" in capsys.readouterr().err
    assert main(["export", "video", str(run), str(row), "--audio", "baseline"]) == 2
    assert "audio=baseline needs a baseline" in capsys.readouterr().err
