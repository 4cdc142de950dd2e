"""Evaluation (and sampled training) episodes, and one episode across runs side by side."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query
from fastapi.responses import Response

from ... import queries, video
from ...frames import episode_wav, frame_png
from ...maps import scene_plan
from ...store import Store
from ..deps import MAX_ID, RunId, get_store
from ..schemas import EpisodeOut, EpisodePage, FloorPlanOut
from .runs import get_run, run_ids, runs_by_ids

router = APIRouter(tags=["episodes"])


@router.get("/api/runs/{run_id}/episodes", response_model=EpisodePage)
def run_episodes(
    run_id: RunId,
    store: Store = Depends(get_store),
    kind: Literal["eval", "train"] | None = None,
    split: Literal["train", "val", "test"] | None = None,
    sounds: Literal["heard", "unheard"] | None = None,
    checkpoint: int | None = Query(None, ge=0, le=MAX_ID, description="checkpoint update"),
    blank: Literal["none", "audio", "visual"] | None = Query(
        None, description="modality probe: 'none' = normal episodes only"
    ),
    episode_id: str | None = Query(None, max_length=64),
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=MAX_ID),
    order: Literal["logged", "newest"] = Query(
        "logged",
        description="logged: in the order the run logged them; newest: those logged at the "
        "latest update first (each evaluation's episodes in their order)",
    ),
):
    get_run(store, run_id)
    where = queries.EpisodeFilter(kind, split, sounds, checkpoint, blank, episode_id)
    total, page = queries.episodes(store, run_id, where, limit, offset, order == "newest")
    return EpisodePage(total=total, limit=limit, offset=offset, items=page)


@router.get("/api/episodes/compare", response_model=dict[str, EpisodeOut | None])
def compare(
    store: Store = Depends(get_store),
    runs: str = run_ids(16, "comma-separated run ids (at most 16)"),
    episode_id: str = Query(..., max_length=64),
    split: Literal["val", "test"] = "val",
    sounds: Literal["heard", "unheard"] = "heard",
):
    """The same episode as each run last evaluated it (null where a run has not)."""
    ids = [r.id for r in runs_by_ids(store, runs)]
    found = queries.same_episode(store, ids, episode_id, split, sounds)
    return {str(k): v for k, v in found.items()}


def _step(store: Store, run_id: int, row_id: int, t: int):
    """The run, the episode row and its pose at step ``t`` (404 / 422 otherwise)."""
    run = get_run(store, run_id)
    episode = queries.episode(store, run_id, row_id)
    if episode is None:
        raise HTTPException(404, f"run {run_id} has no episode row {row_id}")
    if not 0 <= t < len(episode.trajectory):  # a step it does not have, like a row it lacks
        raise HTTPException(404, f"t: the episode has steps 0..{len(episode.trajectory) - 1}")
    return run, episode, episode.trajectory[t]


def _recreated(make, kind: str, run, episode, pose) -> bytes:
    try:
        return make(run.dataset, episode.split, episode.sounds, episode.episode_id, pose)
    except KeyError as exc:  # sampled training episodes are not in a fixed set
        raise HTTPException(404, f"{exc.args[0]}: its {kind} cannot be re-created") from None


STEP = Path(ge=0, le=MAX_ID, description="the episode row's id")
T = Query(0, ge=0, le=100_000, description="step of the trajectory")


@router.get(
    "/api/runs/{run_id}/episodes/{row_id}/frame.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def episode_frame(run_id: RunId, row_id: int = STEP, t: int = T, store: Store = Depends(get_store)):
    """The depth frame (left) and binaural spectrogram (left ear, right ear) at step ``t``."""
    run, episode, pose = _step(store, run_id, row_id, t)
    png = _recreated(frame_png, "frames", run, episode, pose)
    return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/api/runs/{run_id}/episodes/{row_id}/audio.wav",
    response_class=Response,
    responses={200: {"content": {"audio/wav": {}}}},
)
def episode_audio(run_id: RunId, row_id: int = STEP, t: int = T, store: Store = Depends(get_store)):
    """What the agent heard at step ``t``: 1 s of binaural audio, stereo (left ear first)
    16-bit WAV at the dataset's sample rate, the clip convolved with that pose's RIR."""
    run, episode, pose = _step(store, run_id, row_id, t)
    wav = _recreated(episode_wav, "audio", run, episode, pose)
    return Response(wav, media_type="audio/wav", headers={"Cache-Control": "max-age=3600"})


@router.get("/api/runs/{run_id}/scenes/{scene_id}/plan", response_model=FloorPlanOut)
def floor_plan(
    run_id: RunId,
    scene_id: str = Path(max_length=128, pattern=r"^[\w.-]+$"),
    store: Store = Depends(get_store),
):
    """The floor plan of one of the run's scenes, for top-down maps (walls, doors, furniture)."""
    run = get_run(store, run_id)
    if run.source != "worker":  # trained elsewhere: the plan its client sent, if it did
        plan = queries.floor_plan(store, run_id, scene_id)
        if plan is None:
            raise HTTPException(404, f"scene {scene_id!r}: run {run_id} sent no floor plan")
        return FloorPlanOut(**plan)
    try:
        plan = scene_plan(run.dataset, scene_id)
    except KeyError as exc:
        raise HTTPException(404, f"{exc.args[0]}: no floor plan") from None
    return Response(
        FloorPlanOut(**plan).model_dump_json(),
        media_type="application/json",
        headers={"Cache-Control": "max-age=3600"},  # a scene never changes within a version
    )


@router.get(
    "/api/runs/{run_id}/episodes/{row_id}/video.{fmt}",
    response_class=Response,
    responses={200: {"content": {m: {} for m in video.MEDIA_TYPES.values()}}},
)
def episode_video(
    run_id: RunId,
    fmt: Literal["mp4", "gif", "webp"],
    row_id: int = STEP,
    baseline: int | None = Query(
        None, ge=0, le=MAX_ID, description="side by side with this run's walk of the episode"
    ),
    fps: int = Query(
        4, ge=1, le=video.MAX_STEPS_PER_SECOND, description="steps per second (a frame a step)"
    ),
    view: Literal["depth", "rgb"] = "depth",
    audio: Literal["run", "baseline"] = Query(
        "run", description="whose sound an MP4 plays side by side: this run's or the baseline's"
    ),
    store: Store = Depends(get_store),
):
    """The episode as a video: the agent's view, the top-down map with the path so far and a
    title line (method, episode, SPL), a step per 1/``fps`` s. ``mp4``: H.264 + stereo AAC of
    what the agent heard (each step the first 1/``fps`` s of its audio.wav); ``gif``/``webp``:
    silent, for slides. With ``baseline``, the baseline run's walk of the same episode on the
    right (the shorter walk holds its last frame); the sound is this run's, or with
    ``audio=baseline`` the baseline's (its panel's title starts with a note sign; GIF and WebP
    are silent whatever it says)."""
    try:
        walks = video.walks(store, run_id, row_id, baseline)
        body = video.render(walks, fmt, view, fps, heard=int(audio == "baseline"))
    except video.NotFound as exc:
        raise HTTPException(404, str(exc)) from None
    except video.BadRequest as exc:
        raise HTTPException(422, str(exc)) from None
    except video.CannotRender as exc:
        raise HTTPException(409, str(exc)) from None
    except KeyError as exc:  # an episode id the dataset's fixed set lacks
        raise HTTPException(409, f"{exc.args[0]}: its frames cannot be re-created") from None
    name = video.filename(walks, run_id, fmt, baseline)
    return Response(
        body,
        media_type=video.MEDIA_TYPES[fmt],
        headers={
            "Content-Disposition": f'inline; filename="{name}"',
            "Cache-Control": "max-age=3600",
        },
    )
