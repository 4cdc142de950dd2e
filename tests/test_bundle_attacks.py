"""Result bundles as untrusted input (issue 39): every crafted bundle is refused whole, with one
line naming the file and the field, and leaves the database as it was."""

import contextlib
import gzip
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import zlib
from pathlib import Path

import pytest
from conftest import finished_runs
from sqlalchemy import text

from backend import bundle_files, bundles
from backend.bundles import BundleError, export_runs, import_bundles
from backend.store import Store

TABLES = ("runs", "metric_points", "metric_rollups", "episodes", "checkpoints")


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A bundle of four finished runs, as `avnav bundle export` writes it."""
    root = tmp_path_factory.mktemp("good")
    source = Store(f"sqlite:///{root / 'source.db'}")
    export_runs(source, finished_runs(source), root / "bundle")
    return root / "bundle"


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """A database holding four runs of its own (none of the bundle's), copied for each test."""
    path = tmp_path_factory.mktemp("template") / "target.db"
    finished_runs(Store(f"sqlite:///{path}"))
    return path


@pytest.fixture
def target(template, tmp_path) -> Store:
    # SQLite's backup reads through the write-ahead log, which a plain file copy would miss.
    with sqlite3.connect(template) as src, sqlite3.connect(tmp_path / "target.db") as dst:
        src.backup(dst)
    return Store(f"sqlite:///{tmp_path / 'target.db'}")


def state(store: Store) -> dict[str, int]:
    """Row counts of every table an import writes, after checking the database file whole."""
    with store.read() as s:
        assert s.execute(text("PRAGMA integrity_check")).scalar() == "ok"
        return {t: s.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in TABLES}


@contextlib.contextmanager
def deadline(seconds: float):
    """Fail, rather than hang, if the block takes longer (a FIFO blocks an open for ever)."""

    def expired(*_):
        raise TimeoutError(f"still importing after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def in_creation_order(bundle: Path) -> list[str]:
    """The bundle's runs in the order an import loads them."""
    ids = json.loads((bundle / "manifest.json").read_text())["runs"]
    created = {b: json.loads((bundle / b / "run.json").read_text())["created_at"] for b in ids}
    return sorted(ids, key=created.get)


# ---- what crafts a bundle: each edits the run an import loads last (so that without
# all-or-nothing the others would already be in), or the manifest ---------------------------


def run_json(**fields):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / "run.json"
        row = json.loads(path.read_text())
        row.update(fields)
        path.write_text(json.dumps(row))  # NaN / Infinity written as JSON's extensions

    return craft


def without(field: str):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / "run.json"
        row = json.loads(path.read_text())
        del row[field]
        path.write_text(json.dumps(row))

    return craft


def config(**fields):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / "run.json"
        row = json.loads(path.read_text())
        row["config"].update(fields)
        row.update({k: v for k, v in fields.items() if k in ("seed", "dataset")})
        path.write_text(json.dumps(row))

    return craft


def raw(name: str, content: bytes):
    def craft(bundle: Path, bid: str) -> None:
        (bundle / bid / name).write_bytes(content)

    return craft


def gz(name: str, content: str):
    def craft(bundle: Path, bid: str) -> None:
        with gzip.open(bundle / bid / name, "wt") as f:
            f.write(content)

    return craft


HEADER = "update,env_steps,key,value,wall_time\n"


def points(*lines: str):
    return gz("points.csv.gz", HEADER + "".join(f"{line}\n" for line in lines))


def episode(**fields):
    """The first episode line with ``fields`` replaced (None: the field removed)."""

    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / "episodes.jsonl.gz"
        lines = gzip.open(path, "rt").read().splitlines()
        row = json.loads(lines[0])
        row.update(fields)
        row = {k: v for k, v in row.items() if v is not None}
        with gzip.open(path, "wt") as f:
            f.write("\n".join([json.dumps(row), *lines[1:]]) + "\n")

    return craft


def episode_line(line: str):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / "episodes.jsonl.gz"
        lines = gzip.open(path, "rt").read().splitlines()
        with gzip.open(path, "wt") as f:
            f.write("\n".join([*lines, line]) + "\n")

    return craft


def checkpoints(rows):
    def craft(bundle: Path, bid: str) -> None:
        (bundle / bid / "checkpoints.json").write_text(json.dumps(rows))

    return craft


def truncated(name: str):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / bid / name
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])

    return craft


def missing(name: str):
    def craft(bundle: Path, bid: str) -> None:
        (bundle / bid / name).unlink()

    return craft


def fifo(name: str):
    def craft(bundle: Path, bid: str) -> None:
        (bundle / bid / name).unlink()
        os.mkfifo(bundle / bid / name)

    return craft


def symlinked_file(name: str):
    """The file moved out of the bundle, a link to it left in its place."""

    def craft(bundle: Path, bid: str) -> None:
        outside = bundle.parent / f"outside-{name}"
        shutil.move(bundle / bid / name, outside)
        (bundle / bid / name).symlink_to(outside)

    return craft


def symlinked_folder(bundle: Path, bid: str) -> None:
    outside = bundle.parent / "outside-run"
    shutil.move(bundle / bid, outside)
    (bundle / bid).symlink_to(outside, target_is_directory=True)


def folder_is_a_file(bundle: Path, bid: str) -> None:
    shutil.rmtree(bundle / bid)
    (bundle / bid).write_text("{}")


def bomb(name: str, line: bytes):
    """A gzip file a few hundred KB long that inflates past the limit on inflated bytes: lines
    of ``line`` (empty ones: nothing but the size stops it)."""

    def craft(bundle: Path, bid: str) -> None:
        pack = zlib.compressobj(9, zlib.DEFLATED, 31)  # 31: a gzip stream
        chunk = line * (2**20 // len(line))
        with open(bundle / bid / name, "wb") as f:
            for _ in range(bundle_files.MAX_INFLATED_BYTES // len(chunk) + 2):
                f.write(pack.compress(chunk))
            f.write(pack.flush())

    return craft


def manifest(entry):
    """The manifest's last run replaced by ``entry(bundle, bid)``, a run folder kept outside
    the bundle for entries that point there."""

    def craft(bundle: Path, bid: str) -> None:
        shutil.copytree(bundle / bid, bundle.parent / "outside" / bid)
        shutil.rmtree(bundle / bid)
        path = bundle / "manifest.json"
        data = json.loads(path.read_text())
        data["runs"] = [b for b in data["runs"] if b != bid] + [entry(bundle, bid)]
        path.write_text(json.dumps(data))

    return craft


def manifest_fields(**fields):
    def craft(bundle: Path, bid: str) -> None:
        path = bundle / "manifest.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), **fields}))

    return craft


def listed_twice(bundle: Path, bid: str) -> None:
    path = bundle / "manifest.json"
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "runs": [*data["runs"], bid]}))


def second_run(craft):
    """``craft`` applied to the run an import loads second of four, not the last."""

    def on_second(bundle: Path, bid: str) -> None:
        craft(bundle, in_creation_order(bundle)[1])

    return on_second


RUN, POINTS, EPISODES = "run.json", "points.csv.gz", "episodes.jsonl.gz"
CHECKPOINTS = "checkpoints.json"
MANIFEST = "../manifest.json"  # names the bundle's manifest, not a run's file
FOLDER = "."  # names the run's folder

# (craft, the file the refusal names, the field it names: None for the file as a whole)
CRAFTED = {
    # run.json: the status a result can have, only
    "status-queued": (run_json(status="queued"), RUN, "status"),
    "status-running": (run_json(status="running"), RUN, "status"),
    "status-unknown": (run_json(status="exploded"), RUN, "status"),
    "status-number": (run_json(status=3), RUN, "status"),
    # ... the copies of its config's fields, in range and equal to the config's
    "seed-string": (run_json(seed="4"), RUN, "seed"),
    "seed-float": (run_json(seed=1.5), RUN, "seed"),
    "seed-huge": (run_json(seed=2**40), RUN, "seed"),
    "seed-not-the-config-s": (run_json(seed=7), RUN, "seed"),
    "fusion-not-the-config-s": (run_json(fusion="attention"), RUN, "fusion"),
    # ... its config as an API create checks it, the data folder too
    "config-unknown-field": (config(warp_drive=True), RUN, "config.warp_drive"),
    "config-wrong-type": (config(lr="fast"), RUN, "config.lr"),
    "config-out-of-range": (config(num_envs=-3), RUN, "config.num_envs"),
    "config-not-an-object": (run_json(config=[1, 2]), RUN, "config"),
    "config-data-outside": (config(dataset="soundspaces:/etc"), RUN, "config.dataset"),
    "config-data-dotdot": (config(dataset="soundspaces:data/../../etc"), RUN, "config.dataset"),
    "config-data-nul": (config(dataset="soundspaces:data/\x00"), RUN, "config.dataset"),
    "dataset-too-long": (config(dataset="soundspaces:data/" + "x" * 300), RUN, "dataset"),
    # ... the API's limits on names, tags and notes
    "name-too-long": (run_json(name="x" * 201), RUN, "name"),
    "name-empty": (run_json(name=""), RUN, "name"),
    "name-not-a-string": (run_json(name=5), RUN, "name"),
    "name-nul": (run_json(name="a\x00b"), RUN, "name"),  # Postgres' text cannot hold it
    "tags-too-many": (run_json(tags=[f"t{i}" for i in range(21)]), RUN, "tags"),
    "tag-too-long": (run_json(tags=["x" * 65]), RUN, "tags"),
    "tag-not-a-string": (run_json(tags=[1]), RUN, "tags"),
    "tags-not-a-list": (run_json(tags="study"), RUN, "tags"),
    "notes-too-long": (run_json(notes="x" * 20_001), RUN, "notes"),
    # ... dates that parse, numbers that are finite and of their type
    "created-at-garbage": (run_json(created_at="yesterday"), RUN, "created_at"),
    "created-at-missing": (without("created_at"), RUN, "created_at"),
    "finished-at-number": (run_json(finished_at=5), RUN, "finished_at"),
    "best-val-spl-nan": (run_json(best_val_spl=float("nan")), RUN, "best_val_spl"),
    "progress-infinite": (run_json(progress=float("inf")), RUN, "progress"),
    "update-float": (run_json(update=1.5), RUN, "update"),
    "attempts-negative": (run_json(attempts=-1), RUN, "attempts"),
    "env-steps-huge": (run_json(env_steps=2**63), RUN, "env_steps"),
    "error-not-a-string": (run_json(error={"a": 1}), RUN, "error"),
    # ... the machine it trained on: the record a run writes, text the run page draws
    "machine-not-an-object": (run_json(machine="Zen 5"), RUN, "machine"),
    "machine-unknown-field": (run_json(machine={"gpu_model": "H100"}), RUN, "machine.gpu_model"),
    "machine-flag-markup": (
        run_json(machine={"cpu_flags": ["avx2", "<img src=x onerror=alert(1)>"]}),
        RUN,
        "machine.cpu_flags",
    ),
    "machine-flags-too-many": (run_json(machine={"cpu_flags": ["f"] * 1001}), RUN, "machine"),
    "machine-cores-negative": (run_json(machine={"cores": -2}), RUN, "machine.cores"),
    "machine-memory-string": (run_json(machine={"memory_gb": "lots"}), RUN, "machine.memory_gb"),
    "machine-host-too-long": (run_json(machine={"host": "h" * 256}), RUN, "machine.host"),
    "machine-host-nul": (run_json(machine={"host": "vm\x00"}), RUN, "machine.host"),
    # ... no field a bundle does not carry (where it ran here, its folder)
    "run-dir-planted": (run_json(run_dir="/etc"), RUN, "run_dir"),
    "wrong-bundle-id": (run_json(bundle_id="0123456789abcdef"), RUN, "bundle_id"),
    "run-json-not-an-object": (raw(RUN, b"[1, 2]"), RUN, None),
    "run-json-bad-json": (raw(RUN, b'{"name": '), RUN, None),
    "run-json-not-utf8": (raw(RUN, b'{"name": "\xff\xfe"}'), RUN, None),
    "run-json-deep-nesting": (raw(RUN, b'{"config": ' + b"[" * 100_000), RUN, None),
    "run-json-missing": (missing(RUN), RUN, None),
    "run-json-symlink": (symlinked_file(RUN), RUN, None),
    "run-json-fifo": (fifo(RUN), RUN, None),
    # points.csv.gz: five typed columns, finite values, keys a column holds
    "points-not-a-number": (points("1,16,loss,not-a-number,0.0"), POINTS, "value"),
    "points-nan": (points("1,16,loss,nan,0.0"), POINTS, "value"),
    "points-infinite-time": (points("1,16,loss,0.5,inf"), POINTS, "wall_time"),
    "points-update-float": (points("1.5,16,loss,0.5,0.0"), POINTS, "update"),
    "points-update-huge": (points(f"{2**40},16,loss,0.5,0.0"), POINTS, "update"),
    "points-short-row": (points("1,16,loss"), POINTS, None),
    "points-key-too-long": (points(f"1,16,{'k' * 101},0.5,0.0"), POINTS, "key"),
    "points-key-empty": (points("1,16,,0.5,0.0"), POINTS, "key"),
    "points-key-nul": (points("1,16,lo\x00ss,0.5,0.0"), POINTS, "key"),
    "points-huge-field": (points(f"1,16,{'k' * 200_000},0.5,0.0"), POINTS, None),
    "points-header": (gz(POINTS, "a,b,c,d,e\n1,16,loss,0.5,0.0\n"), POINTS, "header"),
    "points-not-gzip": (raw(POINTS, HEADER.encode()), POINTS, None),
    "points-truncated": (truncated(POINTS), POINTS, None),
    "points-missing": (missing(POINTS), POINTS, None),
    "points-symlink": (symlinked_file(POINTS), POINTS, None),
    "points-fifo": (fifo(POINTS), POINTS, None),
    "points-bomb": (bomb(POINTS, b" " * 4096), POINTS, None),  # one endless line
    # episodes.jsonl.gz: one record a line, the record's fields of their types
    "episodes-bad-json": (episode_line('{"spl": '), EPISODES, None),
    "episodes-not-an-object": (episode_line("[1, 2]"), EPISODES, None),
    "episodes-unknown-field": (episode(evil=1), EPISODES, "evil"),
    "episodes-missing-field": (episode(spl=None), EPISODES, "spl"),
    "episodes-wrong-type": (episode(num_steps="many"), EPISODES, "num_steps"),
    "episodes-nan": (episode(spl=float("nan")), EPISODES, "spl"),
    "episodes-trajectory-shape": (episode(trajectory=[[1.0]]), EPISODES, "trajectory"),
    "episodes-trajectory-strings": (episode(trajectory=[["a", "b", "c"]]), EPISODES, "trajectory"),
    "episodes-id-too-long": (episode(episode_id="x" * 65), EPISODES, "episode_id"),
    "episodes-kind": (episode(kind="evil"), EPISODES, "kind"),
    "episodes-nul": (episode(scene_id="tiny\x00"), EPISODES, "scene_id"),
    "episodes-deep-nesting": (episode_line("[" * 100_000), EPISODES, None),
    "episodes-truncated": (truncated(EPISODES), EPISODES, None),
    "episodes-missing": (missing(EPISODES), EPISODES, None),
    "episodes-fifo": (fifo(EPISODES), EPISODES, None),
    "episodes-bomb": (bomb(EPISODES, b" " * 1023 + b"\n"), EPISODES, None),  # blank lines
    # checkpoints.json: a list of updates with finite metrics
    "checkpoints-not-a-list": (checkpoints({"update": 2}), CHECKPOINTS, None),
    "checkpoints-metric-string": (
        checkpoints([{"update": 2, "env_steps": 32, "metrics": {"val/spl": "high"}}]),
        CHECKPOINTS,
        "metrics",
    ),
    "checkpoints-metric-infinite": (
        checkpoints([{"update": 2, "env_steps": 32, "metrics": {"val/spl": float("inf")}}]),
        CHECKPOINTS,
        "metrics",
    ),
    "checkpoints-path-planted": (
        checkpoints([{"update": 2, "env_steps": 32, "metrics": {}, "path": "/etc/passwd"}]),
        CHECKPOINTS,
        "path",
    ),
    "checkpoints-update-string": (
        checkpoints([{"update": "2", "env_steps": 32, "metrics": {}}]),
        CHECKPOINTS,
        "update",
    ),
    "checkpoints-bad-json": (raw(CHECKPOINTS, b"[{"), CHECKPOINTS, None),
    "checkpoints-missing": (missing(CHECKPOINTS), CHECKPOINTS, None),
    # the run folder: a real folder inside the bundle
    "folder-symlink": (symlinked_folder, FOLDER, None),
    "folder-is-a-file": (folder_is_a_file, FOLDER, None),
    "folder-missing": (lambda bundle, bid: shutil.rmtree(bundle / bid), FOLDER, None),
    # the manifest: plain names of folders inside the bundle, each once
    "manifest-dotdot": (manifest(lambda b, bid: f"../outside/{bid}"), MANIFEST, "runs"),
    "manifest-absolute": (
        manifest(lambda b, bid: str(b.parent / "outside" / bid)),
        MANIFEST,
        "runs",
    ),
    "manifest-not-a-string": (manifest(lambda b, bid: 5), MANIFEST, "runs"),
    "manifest-listed-twice": (listed_twice, MANIFEST, "runs"),
    "manifest-runs-not-a-list": (manifest_fields(runs="abc"), MANIFEST, "runs"),
    "manifest-title-not-a-string": (manifest_fields(title=["x"]), MANIFEST, "title"),
    "manifest-claims-markup": (manifest_fields(claims="crfn:<b>x</b>"), MANIFEST, "claims"),
    "manifest-claims-not-a-string": (manifest_fields(claims=["crfn:concat"]), MANIFEST, "claims"),
    "manifest-sounds-unknown": (manifest_fields(sounds="both"), MANIFEST, "sounds"),
    "manifest-deep-nesting": (
        lambda bundle, bid: (bundle / "manifest.json").write_text("[" * 100_000),
        MANIFEST,
        None,
    ),
    # a multi-run bundle whose second run is bad: none of its runs
    "second-run-bad-points": (second_run(points("1,16,loss,nan,0.0")), POINTS, "value"),
    "second-run-queued": (second_run(run_json(status="queued")), RUN, "status"),
}


def crafted(good: Path, tmp_path: Path, name: str) -> tuple[Path, str]:
    """A copy of the good bundle, crafted as ``name`` says; and the run folder it names."""
    bundle = tmp_path / "bundle"
    shutil.copytree(good, bundle)
    bid = in_creation_order(bundle)[-1]
    craft = CRAFTED[name][0]
    craft(bundle, bid)
    if name.startswith("second-run"):
        bid = in_creation_order(good)[1]
    return bundle, bid


def expected_place(bundle: Path, bid: str, file: str, field: str | None) -> re.Pattern:
    """What the refusal must start with: the file's path, then (when it is about one field)
    the line or the list item it is on, if any, and the field."""
    path = re.escape(str(os.path.normpath(bundle / bid / file)))
    if field is None:
        return re.compile(rf"{path}[: ]")
    return re.compile(rf"{path}(?: line \d+)?:(?: item \d+:)? {re.escape(field)}\b")


@pytest.mark.parametrize("name", CRAFTED)
def test_a_crafted_bundle_is_refused_whole_in_one_line(good, target, tmp_path, name):
    bundle, bid = crafted(good, tmp_path, name)
    _, file, field = CRAFTED[name]
    before = state(target)
    with deadline(20), pytest.raises(BundleError) as refused:
        import_bundles(target, bundle)
    message = str(refused.value)
    assert "\n" not in message
    assert expected_place(bundle, bid, file, field).match(message), message
    assert state(target) == before  # not one row of it, and the file whole


@pytest.mark.parametrize(
    ("name", "stopped_by"),
    [
        ("points-bomb", f"line 1: longer than {bundle_files.MAX_LINE_BYTES:,} bytes"),
        ("episodes-bomb", f"inflates past {bundle_files.MAX_INFLATED_BYTES:,} bytes"),
    ],
)
def test_a_gzip_bomb_is_stopped_at_a_limit_not_inflated_whole(good, target, tmp_path, name,
                                                              stopped_by):  # fmt: skip
    bundle, _ = crafted(good, tmp_path, name)
    assert (bundle / in_creation_order(bundle)[-1] / CRAFTED[name][1]).stat().st_size < 2**20
    with pytest.raises(BundleError, match=stopped_by):
        import_bundles(target, bundle)


def test_limits_hold_the_shipped_study_with_room_to_spare():
    """The limits are generous: the shipped study's largest files are far below them."""
    study = Path(__file__).resolve().parents[1] / "results" / "crfn-quick-v1"
    if not (study / "manifest.json").exists():
        pytest.skip("no shipped study")
    files = [p for p in study.glob("*/*") if p.is_file()]
    gzipped = [p for p in files if p.suffix == ".gz"]
    largest_gz = max(p.stat().st_size for p in gzipped)
    largest_inflated = max(len(gzip.open(p).read()) for p in gzipped)
    largest_json = max(p.stat().st_size for p in files if p.suffix == ".json")
    assert largest_gz * 50 < bundle_files.MAX_GZIP_BYTES
    assert largest_inflated * 20 < bundle_files.MAX_INFLATED_BYTES
    assert largest_json * 100 < bundle_files.MAX_JSON_BYTES
    total = sum(len(gzip.open(p).read()) for p in gzipped)
    assert total * 2.5 < bundle_files.MAX_BUNDLE_BYTES


@pytest.mark.parametrize(
    ("limit", "value", "words"),
    [
        ("MAX_GZIP_BYTES", 200, "bytes compressed, more than the 200 allowed"),
        ("MAX_BUNDLE_BYTES", 20_000, "passes 20,000 inflated bytes in all"),
        ("MAX_JSON_BYTES", 1000, "bytes, more than the 1,000 allowed"),
        ("MAX_LINE_BYTES", 100, "longer than 100 bytes"),
    ],
)
def test_each_size_limit_refuses_what_exceeds_it(good, target, tmp_path, monkeypatch, limit,
                                                 value, words):  # fmt: skip
    bundle = tmp_path / "bundle"
    shutil.copytree(good, bundle)
    monkeypatch.setattr(bundle_files, limit, value)
    before = state(target)
    with pytest.raises(BundleError, match=words):
        import_bundles(target, bundle)
    assert state(target) == before


def test_the_good_bundle_and_its_harmless_variants_import_whole(good, target, tmp_path):
    """What the checks let through: a whole bundle, a failed and a cancelled run, a run written
    before a column existed, times with an offset (stored as UTC)."""
    bundle = tmp_path / "bundle"
    shutil.copytree(good, bundle)
    first, second, third, _ = in_creation_order(bundle)
    run_json(status="failed", error="CUDA out of memory")(bundle, first)
    run_json(status="cancelled", finished_at="2026-01-02T03:04:05+02:00")(bundle, second)
    without("num_updates")(bundle, third)
    before = state(target)
    report = import_bundles(target, bundle, tags=["shipped"])
    assert len(report.imported) == 4 and not report.present
    after = state(target)
    assert after["runs"] == before["runs"] + 4
    # The bundle's runs are copies of the database's, less the val check's episode record.
    assert after["metric_points"] == 2 * before["metric_points"]
    assert after["checkpoints"] == 2 * before["checkpoints"]
    assert after["episodes"] == before["episodes"] + 4 * 13
    runs = {r.bundle_id: r for r in target.list_runs()}
    assert runs[first].status == "failed" and runs[first].error == "CUDA out of memory"
    assert runs[second].finished_at.isoformat() == "2026-01-02T01:04:05"
    assert runs[third].num_updates == 0
    assert runs[first].tags == ["study", "shipped"]
    again = import_bundles(target, bundle)
    assert again.present == report.imported and not again.imported
    assert state(target) == after


def test_import_tags_over_the_limit_are_refused(good, target, tmp_path):
    bundle = tmp_path / "bundle"
    shutil.copytree(good, bundle)
    before = state(target)
    with pytest.raises(BundleError, match=r"run\.json: tags: .*20"):
        import_bundles(target, bundle, tags=[f"extra{i}" for i in range(20)])
    assert state(target) == before


def test_the_cli_refuses_a_crafted_bundle_in_one_line(good, tmp_path):
    bundle, bid = crafted(good, tmp_path, "episodes-truncated")
    env = {**os.environ, "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'cli.db'}"}
    r = subprocess.run([sys.executable, "-m", "backend", "bundle", "import", str(bundle)],
                       capture_output=True, text=True, env=env, timeout=120)  # fmt: skip
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert f"{bid}/episodes.jsonl.gz" in r.stderr
    assert Store(env["AVNAV_DATABASE_URL"]).list_runs() == []


def _shipped(client, results: Path):
    import dataclasses

    settings = client.app.state.settings
    client.app.state.settings = dataclasses.replace(settings, results_dir=results)
    return settings


def test_a_crafted_shipped_study_is_a_409_naming_the_file(client, good, tmp_path):
    crafted(good, tmp_path / "results", "episodes-truncated")
    (tmp_path / "results" / "bundle").rename(tmp_path / "results" / "study")
    settings = _shipped(client, tmp_path / "results")
    try:
        r = client.post("/api/shipped/study/import", headers={"Content-Type": "application/json"})
    finally:
        client.app.state.settings = settings
    assert r.status_code == 409 and "episodes.jsonl.gz" in r.json()["detail"], r.text
    assert client.get("/api/runs").json()["total"] == 0


def test_two_shipped_imports_at_once_give_one_import_and_one_already_present(
    client, good, tmp_path, monkeypatch
):
    """A double click: both requests read the bundle before either writes; the second finds
    the runs present, never a 503."""
    results = tmp_path / "results"
    results.mkdir()
    shutil.copytree(good, results / "study")
    both_reading_first(monkeypatch)
    answers = []

    def click():
        r = client.post("/api/shipped/study/import", headers={"Content-Type": "application/json"})
        answers.append((r.status_code, r.json()))

    settings = _shipped(client, results)
    try:
        clicks = [threading.Thread(target=click) for _ in range(2)]
        for t in clicks:
            t.start()
        for t in clicks:
            t.join(timeout=60)
    finally:
        client.app.state.settings = settings
    assert [code for code, _ in answers] == [200, 200], answers
    assert sorted((a["imported"], a["present"]) for _, a in answers) == [(0, 4), (4, 0)]
    assert answers[0][1]["run_ids"] == answers[1][1]["run_ids"]
    assert client.get("/api/runs").json()["total"] == 4


def both_reading_first(monkeypatch) -> None:
    """Hold each of two importing threads at its first points file until the other is there
    too: both have looked for the runs before either writes them."""
    barrier, local = threading.Barrier(2), threading.local()
    read_points = bundles._read_points

    def held(*args, **kwargs):
        if not getattr(local, "waited", False):
            local.waited = True
            with contextlib.suppress(threading.BrokenBarrierError):
                barrier.wait(timeout=10)
        return read_points(*args, **kwargs)

    monkeypatch.setattr(bundles, "_read_points", held)


def test_two_imports_at_once_on_postgres_import_once(good, postgres_server, monkeypatch):
    """Postgres does not serialise writers as SQLite does: an advisory lock makes them."""
    store = Store(postgres_server.create_database("bundle_race"))
    both_reading_first(monkeypatch)
    reports, errors = [], []

    def run():
        try:
            reports.append(import_bundles(store, good))
        except Exception as exc:  # the test reports what went wrong, in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert errors == []
    assert sorted((len(r.imported), len(r.present)) for r in reports) == [(0, 4), (4, 0)]
    assert len(store.list_runs()) == 4


def test_every_column_a_bundle_carries_is_checked():
    """A new column of the runs table, or a new field of EpisodeRecord, is refused by an import
    until its check is written (BundleRun, the episode model)."""
    assert set(bundles.BundleRun.model_fields) == {"bundle_id", *bundles.RUN_FIELDS}
    assert set(bundles._EPISODE.model_fields) == set(bundles.EPISODE_ROW)


def test_the_data_folder_check_bundles_share_with_the_api_refuses_a_nul(client, tmp_path):
    """A NUL in a path made the check itself fail (ValueError, a 500); now it is a refusal
    (the API's schema refuses it first: a 422 naming the field)."""
    from backend.inputs import check_data_folder
    from trainer.config import ConfigError
    from trainer.presets import preset_config

    config = preset_config("smoke").model_copy(update={"dataset": "soundspaces:data/\x00"})
    with pytest.raises(ConfigError, match="must lie inside AVNAV_DATA"):
        check_data_folder(config, tmp_path)
    r = client.post("/api/runs", json={"config": {"dataset": "soundspaces:data/\u0000"}})
    assert r.status_code == 422 and r.json()["problems"][0]["field"] == "config.dataset", r.text
