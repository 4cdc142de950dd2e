"""The ``avnav`` console script: the trainer's commands plus the store and worker commands."""

from __future__ import annotations

import argparse
import gc
import json
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from trainer.cli import build_parser, run
from trainer.cli_options import config_sources, json_output
from trainer.time_left import duration_text
from trainer.tracking import STATUSES


def _store():
    from .settings import load_settings
    from .store import Store

    return Store(load_settings().database_url)


def cmd_submit(args) -> int:
    from trainer.config import load_config_file, parse_set

    from .sweeps import base_config, expand, parse_sweep

    overrides = parse_set(args.set or [])
    named = _sweep_preset(args)
    if not (args.preset or args.config):
        raise ValueError("give --preset NAME (see `avnav presets`) or --config FILE")
    fields = load_config_file(args.config) if args.config else {}
    base = base_config(args.preset, {**fields, **overrides})
    grid = {**named.get("grid", {}), **parse_sweep(args.sweep or [])}
    seeds = args.seeds if args.seeds is not None else named.get("seeds", 1)
    configs = expand(base, grid, seeds)  # every config is validated before anything is queued
    sweep = {"base_config": base, "grid": grid, "seeds": seeds} if grid or seeds > 1 else None
    if args.dry_run:
        return _dry_run(configs, grid, args.json)
    ids = _store().create_runs(
        configs, preset=args.preset, name=args.name, tags=args.tag or [], sweep=sweep
    )
    if args.json:
        print(json.dumps(ids))
    else:
        print(" ".join(map(str, ids)))
    return 0


def _dry_run(configs, grid: dict, as_json: bool) -> int:
    """``avnav submit --dry-run``: the runs it would queue (what tells them apart) and how long
    the queue's forecast says they take, with nothing queued."""
    from .forecast import estimate
    from .settings import load_settings

    dumped = [c.model_dump() for c in configs]
    times = estimate(_store(), load_settings().heartbeat_timeout, dumped)
    if as_json:
        # POST /api/sweeps' dry run (SweepOut), with the configs it would queue.
        print(json.dumps({"ids": [], "count": 0, "planned": len(dumped), "dry_run": True,
                          "estimate": times, "configs": dumped}, indent=2))  # fmt: skip
        return 0
    shown = ("fusion", "dataset", "sounds", "seed", "num_updates")  # columns of their own
    swept = [k for k in grid if k not in shown]
    print(f"would queue {len(dumped)} run{'s' if len(dumped) != 1 else ''} (--dry-run: "
          "nothing queued)")  # fmt: skip
    print(f"{'':>5}  {'fusion':<14} {'dataset':<13} {'sounds':<7} {'seed':>4} {'updates':>8}"
          + "".join(f"  {k}" for k in swept))  # fmt: skip
    for i, c in enumerate(dumped, 1):
        print(f"{i:>5}  {c['fusion']:<14} {c['dataset'][:13]:<13} {c['sounds']:<7} "
              f"{c['seed']:>4} {c['num_updates']:>8,}"
              + "".join(f"  {k}={c[k]}" for k in swept))  # fmt: skip
    print(_estimate_text(times, len(dumped)))
    return 0


def _estimate_text(times: dict, runs: int) -> str:
    """SweepEstimate's fields in a line, as the launch page says them."""
    if not times["timed"]:
        return ("time: unknown (no finished or running run here did this work to time it by); "
                "`avnav study plan` sizes one from pilot runs")  # fmt: skip
    low, high = times["shortest_seconds"], times["longest_seconds"]
    each = f"~{duration_text(low)}" + (f" to ~{duration_text(high)}" if high > low * 1.05 else "")
    basis = "running runs' projections" if times["projected"] else "finished runs"
    text = f"each {each} (the median of {times['timed_from']}+ {basis} of its work)"
    if times["timed"] < runs:
        text += f"; {runs - times['timed']} of them untimed"
    if times["work_seconds"] is not None:
        text += f"; {duration_text(times['work_seconds'])} of training in all"
    if not times["slots"]:
        return text + "; no worker is alive to take them (start one: avnav worker)"
    if times["done_in_seconds"] is not None:
        ahead = f" after {times['ahead']} run{'s' if times['ahead'] != 1 else ''} ahead"
        slots = f"{times['slots']} worker slot{'s' if times['slots'] != 1 else ''}"
        text += (f"; all done in ~{duration_text(times['done_in_seconds'])} "
                 f"({_clock(times['done_in_seconds'])}){ahead if times['ahead'] else ''} "
                 f"on {slots}")  # fmt: skip
    return text


def _sweep_preset(args) -> dict:
    """``--sweep-preset NAME``: its preset, grid and seeds (``--sweep`` rows and ``--seeds``
    over them), named after it unless ``--name`` says otherwise; {} without one."""
    if not args.sweep_preset:
        return {}
    from trainer.presets import SWEEP_PRESETS

    named = SWEEP_PRESETS.get(args.sweep_preset)
    if named is None:
        raise ValueError(
            f"sweep preset {args.sweep_preset!r} is unknown; `avnav presets --sweeps` lists them"
        )
    if args.preset and args.preset != named["preset"]:
        raise ValueError(
            f"--sweep-preset {args.sweep_preset} is of preset {named['preset']}: give no --preset"
        )
    args.preset = named["preset"]
    args.name = args.name or args.sweep_preset
    return named


def cmd_sweep(args) -> int:
    """One sweep as its page reads it: per swept value the mean, its interval and n."""
    from .sweep_view import UnknownSweep, sweep_view

    try:
        view = sweep_view(_store(), args.id, args.metric)
    except UnknownSweep as exc:
        raise ValueError(f"{exc}; `avnav runs` lists the runs and their sweep ids") from None
    if args.json:
        print(json.dumps(view, indent=2, default=str))
        return 0
    print(f"sweep {view['id']} {view['name']}: {view['metric_label']} (%), {view['interval']}")
    for f in view["per_field"]:
        print(f"\n{f['field']}")
        for v in f["values"]:
            if v["mean"] is None:
                print(f"  {v['value']!s:>12}  no run scored yet")
                continue
            interval = f" [{v['low']:.1f}, {v['high']:.1f}]" if v["n"] > 1 else ""
            print(f"  {v['value']!s:>12}  {v['mean']:6.1f}{interval}  n={v['n']}")
    print(f"\n{view['scored']} of {len(view['runs'])} runs scored; best first:")
    for r in view["runs"]:
        score = "—" if r["metric"] is None else f"{r['metric']:.1f}"
        print(f"  #{r['id']:<6} {score:>6}  {r['status']:<9} {r['name']}")
    return 0


def cmd_runs(args) -> int:
    from .forecast import forecast
    from .queries import eta_seconds
    from .settings import load_settings

    settings = load_settings()
    store = _store()
    runs = store.list_runs(args.status)
    waiting = any(r.status == "queued" for r in runs)
    plan = forecast(store, settings.heartbeat_timeout) if waiting else None
    ahead = {r.id: r for r in plan.runs if r.status == "queued"} if plan else {}
    rows = [
        {
            "id": r.id,
            "name": r.name,
            "status": r.status,
            "preset": r.preset,
            "fusion": r.fusion,
            "dataset": r.dataset,
            "seed": r.seed,
            "progress": round(r.progress, 4),
            "update": r.update,
            "fps": r.fps,
            "best_val_spl": r.best_val_spl,
            "worker": r.worker_id,
            "error": r.error,
            "phase": r.phase,
            "eta_seconds": eta_seconds(r.status, r.eta_seconds),
            # A queued run's forecast (None if it was taken or cancelled since it was listed).
            "starts_in_seconds": getattr(ahead.get(r.id), "starts_in", None),
            "done_in_seconds": getattr(ahead.get(r.id), "done_in", None),
        }
        for r in runs
    ]
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    if not rows:
        print("no runs" + (f" with status {args.status}" if args.status else ""))
        return 0
    print(f"{'id':>5}  {'status':<9} {'progress':>8}  {'fusion':<10} {'dataset':<13} seed  name")
    for r in rows:
        now = _now_text(r)
        print(
            f"{r['id']:>5}  {r['status']:<9} {100 * r['progress']:7.1f}%  {r['fusion']:<10} "
            f"{r['dataset'][:13]:<13} {r['seed']:>4}  {r['name']}{f'  ({now})' if now else ''}"
        )
    if plan is not None:
        print(_queue_text(sum(r.status == "queued" for r in plan.runs), plan))
    return 0


def _now_text(row: dict) -> str:
    """What a run is doing, and when it will be done: '(training, 1h 26m left)'; a queued
    run's forecast: '(starts in ~1h 30m, done in ~3h 7m)'."""
    if row["status"] == "queued":
        start, done = row["starts_in_seconds"], row["done_in_seconds"]
        if start is None:
            return ""
        starts = f"starts in ~{duration_text(start)}" if start >= 1 else "starts now"
        return starts if done is None else f"{starts}, done in ~{duration_text(done)}"
    left = row["eta_seconds"]
    if row["phase"] and left is not None:
        return f"{row['phase']}, {duration_text(left)} left"
    return row["phase"] or ""


def _queue_text(queued: int, plan) -> str:
    """The queue's forecast in a line (backend/forecast.py says how it is made)."""
    runs = f"{queued} run{'s' if queued != 1 else ''} queued"
    if not plan.slots:
        work = plan.work_seconds
        todo = f" (~{duration_text(work)} of running)" if work is not None else ""
        return f"{runs}{todo}; no worker is alive to take them (start one: avnav worker)"
    slots = f"{plan.slots} worker slot{'s' if plan.slots != 1 else ''}"
    if plan.done_in is None:
        return f"{runs} on {slots}; some have no finished run of their length to time them by"
    return f"{runs}: all done in ~{duration_text(plan.done_in)} ({_clock(plan.done_in)}) on {slots}"


def _clock(seconds: float) -> str:
    """The local time ``seconds`` from now, as the dashboard writes it: 'about 18:35 today',
    '07:40 tomorrow', 'Sat 09:10' within a week, '2027-01-23 09:10' after."""
    import datetime as dt

    now = dt.datetime.now().astimezone()
    then = now + dt.timedelta(seconds=seconds)
    days = (then.date() - now.date()).days
    hm = f"{then:%H:%M}"
    if days == 0:
        return f"about {hm} today"
    if days == 1:
        return f"about {hm} tomorrow"
    return f"about {then:%a} {hm}" if days < 7 else f"about {then:%Y-%m-%d} {hm}"


def cmd_cancel(args) -> int:
    try:
        status = _store().request_cancel(args.id)
    except KeyError:
        raise ValueError(f"run {args.id} does not exist") from None
    if status == "running":
        print(f"run {args.id}: asked to stop; its worker checkpoints and marks it cancelled")
    else:
        print(f"run {args.id}: {status}")
    return 0


def cmd_resume(args) -> int:
    from trainer.config import parse_set

    overrides = parse_set(args.set or [])  # known fields; the store checks a resume takes them
    try:
        _store().resume(args.id, overrides)
    except KeyError:
        raise ValueError(f"run {args.id} does not exist") from None
    changed = "".join(f", {k}={v}" for k, v in overrides.items())
    print(f"run {args.id}: queued again; a worker resumes it from its latest checkpoint{changed}")
    return 0


def cmd_archive(args) -> int:
    try:
        _store().set_archived(args.id, not args.undo)
    except KeyError:
        raise ValueError(f"run {args.id} does not exist") from None
    print(f"run {args.id}: {'shown in lists again' if args.undo else 'archived'}")
    return 0


def cmd_delete(args) -> int:
    from .settings import load_settings
    from .store import remove_run_folder

    if not args.yes:
        raise ValueError(
            f"deleting run {args.id} removes its points, episodes, checkpoints and run folder "
            "for good: add --yes (or `avnav archive` to only hide it)"
        )
    try:
        folder = _store().delete(args.id)
    except KeyError:
        raise ValueError(f"run {args.id} does not exist") from None
    if (path := remove_run_folder(folder, load_settings().runs_dir)) is not None:
        print(f"run {args.id}: deleted, with its folder {path}")
    else:
        print(
            f"run {args.id}: deleted (its folder {folder or '-'} is not in the runs folder: kept)"
        )
    return 0


def cmd_bundle_export(args) -> int:
    import sys

    from .bundles import export_runs

    store = _store()
    wanted = list(args.ids)
    if args.tag:
        tagged = [r for r in store.list_runs() if args.tag in (r.tags or [])]
        if not tagged:
            raise ValueError(f"no run has the tag {args.tag!r} (`avnav runs` lists the runs)")
        for r in tagged:  # as the study's verdicts read it: finished, not archived
            if r.id in wanted:
                continue  # asked for by id: export_runs says why, if it cannot
            if r.archived_at is not None:
                print(f"run {r.id}: left, archived", file=sys.stderr)
            elif r.status != "finished":
                print(f"run {r.id} ({r.status}): left, not finished", file=sys.stderr)
            else:
                wanted.append(r.id)
    if not wanted:
        raise ValueError("nothing to export: give run ids, or --tag with finished runs")
    args.ids = wanted
    ids = export_runs(
        store,
        args.ids,
        args.out,
        all_episodes=args.all_episodes,
        title=args.title,
        claims=args.claims,
        sounds=args.sounds,
    )
    for run_id, bid in zip(args.ids, ids, strict=True):
        print(f"run {run_id} -> {args.out}/{bid}")
    return 0


def cmd_bundle_import(args) -> int:
    from .bundles import import_bundles

    report = import_bundles(_store(), args.folder, tags=args.tag or [])
    for bid, run_id in report.imported.items():
        print(f"{bid}: imported as run {run_id}")
    for bid, run_id in report.present.items():
        print(f"{bid}: already here as run {run_id} (left as it is)")
    return 0


def cmd_sync(args) -> int:
    import avnav
    from avnav._sync import said
    from avnav._transport import Refused, Unreachable

    try:
        rows = avnav.sync(args.folder, args.url)
    except (Unreachable, Refused) as exc:
        raise ValueError(f"{exc} (nothing was lost: the spool is kept; sync again later)") from None
    if args.json:
        print(json.dumps(rows))
    for row in [] if args.json else rows:
        print(said(row))
    if not rows:
        print(f"{args.folder}: no run spools to send")
    return 0


def _import_overrides(items: list[str]) -> dict:
    """``--set K=V`` of an import: any key (a foreign run's settings), V read as JSON when it
    parses (seed=0 is a number), else as text."""
    out = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected key=value")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def _print_import(report, as_json: bool) -> int:
    """The report, per run and what was skipped; 1 when nothing could be imported."""
    import sys

    if as_json:
        print(json.dumps(report.to_dict(), indent=2))
        return 0 if report.runs else 1
    for folder, run_id in report.runs.items():
        points, episodes = report.run_points[folder], report.run_episodes[folder]
        made = "" if report.created[folder] else " (already here: only what it lacked added)"
        more = f", {episodes:,} episodes" if episodes else ""
        print(f"{folder}: run {run_id}, {points:,} points{more}{made}")
    if report.points_present:
        print(f"{report.points_present:,} points were already stored: not written again")
    for line in report.skipped:
        print(f"skipped: {line}", file=sys.stderr)
    if not report.runs:
        print("nothing imported", file=sys.stderr)
        return 1
    return 0


def _say(text: str) -> None:
    import sys

    print(text, file=sys.stderr, flush=True)


def cmd_import_tensorboard(args) -> int:
    from .importers import tensorboard

    if not args.poll > 0:
        raise ValueError(f"--poll {args.poll:g}: seconds between reads, more than 0")
    store = _store()
    if args.follow:
        import signal

        def terminated(*_):
            raise KeyboardInterrupt  # as Ctrl-C: what is there is read, the runs finished

        signal.signal(signal.SIGTERM, terminated)
        _say(f"following {args.folder} every {args.poll:g} s (Ctrl-C stops and finishes the runs)")
    report = tensorboard.import_folder(
        store, args.folder, name=args.name, tags=args.tag or [], follow=args.follow,
        poll_s=args.poll, progress=None if args.json else _say,
    )  # fmt: skip
    return _print_import(report, args.json)


def cmd_import_soundspaces(args) -> int:
    from .importers import soundspaces

    report = soundspaces.import_folder(
        _store(), args.folder, name=args.name, overrides=_import_overrides(args.set or []),
        tags=args.tag or [], progress=None if args.json else _say,
    )  # fmt: skip
    return _print_import(report, args.json)


def cmd_study(args) -> int:
    from .study import Claim, family, markdown, sensitivity_markdown, sensitivity_rows, study_runs

    if args.study_command == "plan":
        return cmd_study_plan(args)
    if not args.tag or not args.claim:
        raise ValueError("avnav study: give --tag and at least one --claim A:B (or: study plan)")

    if args.plan_seeds is not None and args.plan_seeds < 2:
        raise ValueError(f"--plan-seeds {args.plan_seeds}: a Welch test needs 2 seeds a side")
    if args.plan_effect is not None and not args.plan_effect > 0:
        raise ValueError(f"--plan-effect {args.plan_effect:g}: must be a positive difference")
    claims = [Claim.parse(c) for c in args.claim]
    store = _store()
    runs = study_runs(store, args.tag, args.sounds)
    results = family(store, runs, claims, args.metric, args.split, args.margin)
    rows = sensitivity_rows(results, args.plan_seeds, args.plan_effect)
    if args.json:
        for r, row in zip(results, rows, strict=True):
            r["sensitivity"] = row
        print(json.dumps(results, indent=2, default=str))
    else:
        print(markdown(results) + "\n" + sensitivity_markdown(rows), end="")
    return 0


def cmd_study_plan(args) -> int:
    from . import study_plan
    from .study import study_runs

    runs = study_runs(_store(), args.tag, args.sounds)
    arms = args.arms.split(",") if args.arms else None
    tag = args.study_tag or study_plan.study_tag(args.tag)
    if args.part and args.budget is None:
        raise ValueError("--part goes with --budget: the part of the study that fits it")
    part = tuple(args.part.split(":")) if args.part else None
    if part is not None and len(part) != 2:
        raise ValueError(f"--part {args.part}: give two arms A:B, e.g. crfn:concat")
    plan = study_plan.plan(_store(), runs, args.effect, args.claims, args.frames, args.metric,
                           args.split, arms, tag, args.budget, part)  # fmt: skip
    print(json.dumps(plan, indent=2) if args.json else study_plan.markdown(plan), end="")
    return 0


def cmd_worker(args) -> int:
    from .settings import load_settings
    from .worker import Worker

    if args.ray_address and args.executor != "ray":
        raise ValueError("--ray-address is only for --executor ray")
    settings = load_settings()
    store = _store()  # the database first: its errors are the likelier ones
    executor = None
    if args.executor == "ray":
        from .ray_executor import RayExecutor

        executor = RayExecutor(args.ray_address)
    max_parallel = args.max_parallel
    if max_parallel is None and executor is None:
        max_parallel = 1
    worker = Worker(store, settings, max_parallel=max_parallel, executor=executor)
    worker.run(exit_when_idle=args.exit_when_idle)
    return 0


def check_bind(host: str, token: str | None) -> None:
    """Anything but loopback is reachable by others: only with a token guarding changes."""
    from .api.guard import is_loopback

    if not is_loopback(host) and not token:
        raise ValueError(
            f"--host {host}: binding a non-loopback address needs AVNAV_TOKEN set "
            "(every mutating call must then carry it)"
        )


def serve_app(app, host: str, port: int) -> None:
    """uvicorn, telling the app's live streams to end as soon as a stop is asked (Ctrl-C,
    SIGTERM): otherwise an open dashboard tab holds the shutdown for the graceful timeout and
    then fails with 'Exception in ASGI application'."""
    import uvicorn

    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame) -> None:
            app.state.closing.set()
            app.state.feeds.wake_all()  # streams end now, not at their next tick
            super().handle_exit(sig, frame)

    config = uvicorn.Config(
        app, host=host, port=port, log_level="warning", timeout_graceful_shutdown=3
    )
    # What was imported (torch, the simulator: millions of objects) lives as long as the
    # server: out of the garbage collector's sight, a full collection while a client's batch
    # of points is parsed takes microseconds instead of most of the request (profiled).
    gc.freeze()
    threading.Thread(target=_warm_results, args=(app,), name="avnav-warm", daemon=True).start()
    Server(config).run()


def _warm_results(app) -> None:
    """Scores the newest finished runs in the background while the server starts (aggregate.warm):
    only a head start, so a failure is left for the requests to meet and report."""
    from .aggregate import warm

    try:
        warm(app.state.store, app.state.closing)
    except Exception as exc:  # noqa: BLE001 - e.g. the database is down: /api/health says so
        print(f"warm-up of the run results stopped: {exc}", file=sys.stderr, flush=True)


def cmd_serve(args) -> int:

    from .api.app import create_app
    from .settings import load_settings

    settings = load_settings()
    check_bind(args.host, settings.token)
    app = create_app(settings, bind_host=args.host)
    print(f"AVNav Lab API on http://{args.host}:{args.port} (docs at /docs)", flush=True)
    serve_app(app, args.host, args.port)
    return 0


def cmd_up(args) -> int:
    """API + dashboard + viser in this process, one worker beside it; Ctrl-C stops both."""
    import signal

    from .api.app import FRONTEND_DIST, create_app
    from .settings import load_settings
    from .supervisor import WorkerSupervisor

    settings = load_settings()
    check_bind(args.host, settings.token)
    app = create_app(settings, bind_host=args.host)  # creates and migrates the database first
    worker = None
    if args.max_parallel > 0:
        worker = WorkerSupervisor(app.state.store, args.max_parallel)
        app.state.local_worker = worker  # /api/health shows its state
        worker.start()

    def terminated(*_):
        raise SystemExit(143)

    # uvicorn handles SIGTERM itself, then re-raises it once it has stopped; with the default
    # action that would end this process before the worker below is told to stop.
    signal.signal(signal.SIGTERM, terminated)
    url = f"http://{args.host}:{args.port}/"
    if not (FRONTEND_DIST / "index.html").is_file():
        print("the dashboard is not built: `make run` builds it (the API works without it)")
    print(f"AVNav Lab: {url}  (database {settings.database_url}; Ctrl-C stops)", flush=True)
    try:
        serve_app(app, args.host, args.port)
    finally:
        if worker is not None:
            worker.stop()  # the worker checkpoints its runs and puts them back in the queue
        print("AVNav Lab stopped", flush=True)
    return 0


def _bind_options() -> argparse.ArgumentParser:
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument(
        "--host", default="127.0.0.1", help="bind address (non-loopback needs a token)"
    )
    parent.add_argument("--port", type=int, default=8000)
    return parent


def cmd_export_video(args) -> int:
    import sys

    from tqdm import tqdm

    from . import video

    out = args.out or Path(f"run{args.run}-episode{args.episode}.mp4")
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in video.FORMATS:
        raise ValueError(f"--out {out}: end it in .mp4, .gif or .webp (the format)")
    walks = video.walks(_store(), args.run, args.episode, args.baseline)
    steps = max(w.steps for w in walks)
    with tqdm(total=steps, desc=out.name, unit="step", file=sys.stderr) as bar:

        def progress(done: int, _: int) -> None:
            bar.update(done - bar.n)

        try:
            body = video.render(
                walks, fmt, args.view, args.fps, progress, heard=int(args.audio == "baseline")
            )
        except KeyError as exc:  # an episode id the dataset's fixed set lacks
            raise ValueError(f"{exc.args[0]}: its frames cannot be re-created") from None
    out.write_bytes(body)
    print(f"{out}: {steps} steps at {args.fps} per second, {len(body) / 1e6:.2f} MB")
    return 0


def add_backend_commands(sub: argparse._SubParsersAction) -> None:
    bind = _bind_options()
    p = sub.add_parser(
        "up", help="dashboard, API, 3D viewer and a worker on 127.0.0.1:8000", parents=[bind]
    )
    p.add_argument(
        "--max-parallel", type=int, default=1, help="runs the worker trains at once (0: no worker)"
    )
    p.set_defaults(func=cmd_up)

    p = sub.add_parser(
        "serve", help="the HTTP API and dashboard (no worker; see `avnav up`)", parents=[bind]
    )
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser(
        "submit",
        help="queue runs (a preset, seeds, a sweep grid) in the database",
        parents=[config_sources(), json_output("print the ids as JSON")],
    )
    p.add_argument(
        "--seeds", type=int, help="runs per grid point, seeds S, S+1, ... (default 1, or the "
        "sweep preset's)"
    )  # fmt: skip
    p.add_argument(
        "--sweep", action="append", metavar="KEY=V1,V2", help="grid over a field (repeatable)"
    )
    p.add_argument(
        "--sweep-preset",
        metavar="NAME",
        help="a named sweep: its preset, grid and seeds (`avnav presets --sweeps`), e.g. beta_init",
    )
    p.add_argument("--name", help="a name for the runs (default: the preset)")
    p.add_argument("--tag", action="append", help="a tag (repeatable)")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="queue nothing: list the runs it would queue and the queue's forecast for them",
    )
    p.set_defaults(func=cmd_submit)

    p = sub.add_parser(
        "sweep",
        help="a sweep's metric per swept value: mean, 95 %% Student-t interval, n",
        parents=[json_output("print the view as JSON (GET /api/sweeps/ID)")],
    )
    p.add_argument("id", type=int)
    p.add_argument(
        "--metric", default="test_spl", choices=("test_spl", "test_sr", "test_sna", "val_spl",
        "val_sr", "val_sna"), help="default: test SPL of each run's best val checkpoint",
    )  # fmt: skip
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "runs",
        help="list the runs in the database",
        description="Each run's status and progress; a running run's phase and time left; a"
        " queued run's forecast (when it starts and should be done, timed by the finished runs"
        " of its length) and, last, when the whole queue should be done.",
        parents=[json_output()],
    )
    p.add_argument("--status", choices=STATUSES, help="only the runs with this status")
    p.set_defaults(func=cmd_runs)

    p = sub.add_parser("cancel", help="cancel a queued or running run")
    p.add_argument("id", type=int)
    p.set_defaults(func=cmd_cancel)

    p = sub.add_parser("resume", help="queue a failed or cancelled run again (from its checkpoint)")
    p.add_argument("id", type=int)
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change a config field for the rest of the run (repeatable; e.g. lr=1e-4 after "
        "it diverged); only the optimisation's fields: "
        "lr, linear_lr_decay, clip, entropy_coef, value_loss_coef, max_grad_norm, "
        "clip_value_loss, ppo_epochs, num_mini_batch",
    )
    p.set_defaults(func=cmd_resume)

    p = sub.add_parser("archive", help="hide a run from lists (everything it logged is kept)")
    p.add_argument("id", type=int)
    p.add_argument("--undo", action="store_true", help="show it in lists again")
    p.set_defaults(func=cmd_archive)

    p = sub.add_parser("delete", help="delete a finished, failed or cancelled run for good")
    p.add_argument("id", type=int)
    p.add_argument("--yes", action="store_true", help="really delete it (points, episodes, folder)")
    p.set_defaults(func=cmd_delete)

    p = sub.add_parser("bundle", help="result bundles: a run's result without its weights")
    bundle = p.add_subparsers(dest="bundle_command", required=True, metavar="COMMAND")
    q = bundle.add_parser("export", help="write finished runs as bundles (no checkpoints)")
    q.add_argument("ids", type=int, nargs="*", metavar="ID", help="runs to export")
    q.add_argument(
        "--tag",
        help="also every finished run with this tag (a study's; the others are named and left): "
        "run again as runs finish, it adds the new ones and rewrites the others' bytes unchanged",
    )
    q.add_argument("--out", type=Path, required=True, help="the bundle folder (added to)")
    q.add_argument(
        "--all-episodes",
        action="store_true",
        help="also the val checks' and training episodes, and every trajectory (larger)",
    )
    q.add_argument("--title", help="the study's title, shown by the dashboard")
    q.add_argument("--claims", metavar="A:B,...",
                   help="the study's claims between fusions, what its Compare page opens on "
                   "(e.g. crfn:concat,crfn:crfn-nofc)")  # fmt: skip
    q.add_argument("--sounds", choices=("heard", "unheard"), help="the split of its claims")
    q.set_defaults(func=cmd_bundle_export)
    q = bundle.add_parser("import", help="load a bundle folder into the database (idempotent)")
    q.add_argument("folder", type=Path)
    q.add_argument("--tag", action="append", help="a tag for the imported runs (repeatable)")
    q.set_defaults(func=cmd_bundle_import)

    p = sub.add_parser(
        "import",
        help="runs trained elsewhere: TensorBoard event folders, SoundSpaces model folders",
        description="Each run is written in one transaction; importing again finds the same "
        "runs and adds only what they lack. What could not be read is listed (skipped: ...), "
        "the rest imported. docs/TRACKING.md describes what is read and how names map.",
    )
    imports = p.add_subparsers(dest="import_command", required=True, metavar="KIND")
    q = imports.add_parser(
        "tensorboard",
        help="every folder under DIR with event files, as a run (scalars, hparams)",
        parents=[json_output("print the report as JSON")],
    )
    q.add_argument("folder", type=Path, metavar="DIR", help="a folder of event files (or of runs)")
    q.add_argument(
        "--follow",
        action="store_true",
        help="keep reading the growing files (live on the dashboard) until Ctrl-C",
    )
    q.add_argument(
        "--poll",
        type=float,
        default=1.0,
        metavar="S",
        help="with --follow, seconds between reads (default 1)",
    )
    q.add_argument("--name", help="the run's name (default: its folder's)")
    q.add_argument("--tag", action="append", help="a tag for the imported runs (repeatable)")
    q.set_defaults(func=cmd_import_tensorboard)
    q = imports.add_parser(
        "soundspaces",
        help="an ss_baselines model folder D: tb/ curves and stats files, data/ckpt.N.pth, "
        "train.log",
        parents=[json_output("print the report as JSON")],
    )
    q.add_argument("folder", type=Path, metavar="D", help="the model folder (its MODEL_DIR)")
    q.add_argument("--name", help="the run's name (default: the folder's)")
    q.add_argument(
        "--set",
        action="append",
        metavar="K=V",
        help="a setting of the run's config, e.g. method=AV-Nav seed=0 "
        "sounds=unheard dataset=replica; checkpoint=N: the stats files evaluated "
        "ckpt.N (repeatable)",
    )
    q.add_argument("--tag", action="append", help="a tag for the run (repeatable)")
    q.set_defaults(func=cmd_import_soundspaces)

    p = sub.add_parser(
        "study",
        help="verdicts of claims A:B between fusions of tagged runs, Holm over the claims",
        description="Each claim A:B is A minus B on the test episodes all runs share (Welch over "
        "seeds, TOST within --margin), as GET /api/compare; the claims of one call are one "
        "family: Holm adjusts their p values. Verdict: better / worse (Holm p < 0.05), "
        "equivalent (Holm TOST p < 0.05), else inconclusive.",
        parents=[json_output()],
    )
    p.add_argument("--tag", help="the study's runs carry this tag (required)")
    p.add_argument("--sounds", choices=("heard", "unheard"), default="unheard")
    p.add_argument("--claim", action="append", metavar="A:B", help="e.g. crfn:concat (required)")
    p.add_argument("--metric", choices=("spl", "sr", "sna", "softspl"), default="spl")
    p.add_argument("--split", choices=("test", "val"), default="test")
    p.add_argument("--margin", type=float, default=2.0, help="equivalence margin in points")
    p.add_argument(
        "--plan-seeds",
        type=int,
        metavar="N",
        help="also the difference each claim would find with N seeds a side (80 %% power)",
    )
    p.add_argument(
        "--plan-effect",
        type=float,
        metavar="D",
        help="also the seeds a side each claim needs to find a true difference of D points",
    )
    p.set_defaults(func=cmd_study, study_command=None)
    plans = p.add_subparsers(dest="study_command", metavar="plan")
    q = plans.add_parser(
        "plan",
        help="size the next study from pilot runs: seed SD, seeds per arm, hours",
        description="From the finished pilot runs tagged --tag (each fusion an arm): every "
        "run's score, the seeds' SD pooled over the arms, the seeds per arm Welch's test needs "
        "to find a true --effect with 80 % power at 0.05 / --claims (Holm's first step), and "
        "the hours that takes at the frames/s the pilot trained at; with --budget, whether it "
        "fits, and else the largest part that answers one claim (--part A:B).",
        parents=[json_output()],
    )
    q.add_argument("--tag", required=True, help="the pilot's runs carry this tag")
    q.add_argument("--sounds", choices=("heard", "unheard"), default="unheard")
    q.add_argument("--effect", type=float, required=True, metavar="D",
                   help="the true difference to find, in points (e.g. 6.9)")  # fmt: skip
    q.add_argument("--claims", type=int, default=1, help="claims in the family (Holm)")
    q.add_argument("--arms", metavar="A,B", help="the fusions of the study (default: the pilot's)")
    q.add_argument("--frames", type=int, help="frames per run (default: the pilot's)")
    q.add_argument(
        "--study-tag",
        metavar="TAG",
        help="the study's tag in the command that queues it (default: the pilot's without "
        "-pilot, e.g. study:crfn-v2; a tag without -pilot gets -study added)",
    )
    q.add_argument("--metric", choices=("spl", "sr", "sna", "softspl"), default="spl")
    q.add_argument("--split", choices=("test", "val"), default="test")
    q.add_argument("--budget", type=float, metavar="HOURS",
                   help="the hours this machine can train (one run at a time): does it fit, "
                   "and what part answers one claim if not")  # fmt: skip
    q.add_argument("--part", metavar="A:B",
                   help="with --budget: the claim the part answers (default: the first two "
                   "--arms)")  # fmt: skip
    q.set_defaults(func=cmd_study)

    p = sub.add_parser(
        "sync",
        help="send the run spools in a folder (runs logged while the server was unreachable)",
        description="A script that logs with `import avnav` keeps what the store has not "
        "acknowledged in a spool folder (./avnav-spool, or $AVNAV_SPOOL); this sends it. Points "
        "are kept once per key and step, so syncing again never duplicates.",
        parents=[json_output()],
    )
    p.add_argument("folder", type=Path, help="a run's spool, or a folder of them")
    p.add_argument("--url", help="the server (default $AVNAV_URL; none: this machine's database)")
    p.set_defaults(func=cmd_sync)

    p = sub.add_parser("worker", help="claim queued runs and train them")
    p.add_argument(
        "--max-parallel",
        type=int,
        help="runs trained at once (default: 1 here; with Ray one per CPU of the cluster)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: child processes on this machine; ray: one Ray task per run",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="the Ray cluster (host:port of the head); default RAY_ADDRESS, else a local one",
    )
    p.add_argument(
        "--exit-when-idle",
        action="store_true",
        help="stop once no run is queued or running (a dead worker's runs are waited for)",
    )
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser("export", help="export an episode as a video (more exports: the API)")
    exports = p.add_subparsers(dest="export_command", required=True, metavar="WHAT")
    q = exports.add_parser(
        "video",
        help="an evaluation episode as MP4 (with its sound), GIF or WebP",
        description="The agent's depth (or RGB) view, the top-down map with the path so far "
        "and a title line (method, episode, SPL), a step per 1/FPS s; in an MP4 also the "
        "binaural audio heard at each step (the first 1/FPS s of its 1 s clip). With "
        "--baseline, that run's walk of the same episode beside it. docs/VIDEO.md.",
    )
    q.add_argument("run", type=int, metavar="RUN", help="the run")
    q.add_argument(
        "episode", type=int, metavar="EPISODE", help="the episode's row id (as in the API's URLs)"
    )
    q.add_argument("--baseline", type=int, metavar="RUN", help="side by side with this run")
    q.add_argument(
        "--out", type=Path, help="the file; .mp4, .gif or .webp (default RUN-EPISODE.mp4)"
    )
    q.add_argument("--fps", type=int, default=4, help="steps per second, 1 to 30 (default 4)")
    q.add_argument("--view", choices=("depth", "rgb"), default="depth", help="what the agent sees")
    q.add_argument(
        "--audio",
        choices=("run", "baseline"),
        default="run",
        help="whose sound an MP4 plays with --baseline (default: the run's; GIF, WebP: silent)",
    )
    q.set_defaults(func=cmd_export_video)


def main(argv: Sequence[str] | None = None) -> int:
    from .db import StoreError
    from .executors import ExecutorError

    return run(build_parser(add_backend_commands), argv, errors=(StoreError, ExecutorError))
