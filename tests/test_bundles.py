"""Result bundles: export finished runs, import them into another database, the same results."""

import gzip
import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import finished_runs

from backend.bundles import BundleError, export_runs, import_bundles
from backend.store import RunStateError, Store
from trainer.presets import preset_config


def _table(client, ids) -> dict:
    r = client.get("/api/aggregate/table", params={"runs": ",".join(map(str, ids))})
    assert r.status_code == 200, r.text
    return r.json()


def _without_ids(data):
    """The table with every list of run ids taken out (the importing database numbers anew)."""
    if isinstance(data, dict):
        return {k: _without_ids(v) for k, v in data.items() if k != "runs"}
    if isinstance(data, list):
        return [_without_ids(v) for v in data]
    return data


def test_a_bundle_imported_elsewhere_gives_the_same_table_and_series(client, store, tmp_path):
    from backend.models import Run
    from trainer.system_metrics import machine_record

    ids = finished_runs(store)
    with store.write() as s:  # the machine its training process recorded (two of the four)
        s.get(Run, ids[0]).machine = machine_record()
        s.get(Run, ids[1]).machine = {"cpu_model": "AMD EPYC", "cpu_family": "26", "cores": 2}
    out = tmp_path / "bundle"
    bundle_ids = export_runs(store, ids, out)
    assert len(set(bundle_ids)) == 4
    assert json.loads((out / "manifest.json").read_text())["runs"] == sorted(bundle_ids)
    assert not any(p.suffix == ".pt" for p in out.rglob("*"))

    # Into an empty database the runs come back in the order they were created, with the
    # same numbers, whatever order the manifest lists them in.
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "runs": bundle_ids[::-1]}))
    other = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    report = import_bundles(other, out, tags=["shipped"])
    assert sorted(report.imported) == sorted(bundle_ids) and not report.present
    new_ids = [report.imported[b] for b in bundle_ids]
    assert new_ids == ids == sorted(ids)
    for old, new in zip(ids, new_ids, strict=True):
        a, b = store.get_run(old), other.get_run(new)
        assert (b.status, b.seed, b.fusion, b.config) == (a.status, a.seed, a.fusion, a.config)
        assert b.tags == ["study", "shipped"] and b.best_val_spl == a.best_val_spl
        assert b.run_dir is None and b.bundle_id is not None
        for key in ("val/spl", "loss"):
            assert other.series(new, key) == store.series(old, key)  # exact floats
    # The machine comes along: a whole record as it was, a partial one with the rest empty.
    machines = [other.get_run(i).machine for i in new_ids]
    # ... less the host's name, which a shipped bundle would give away.
    assert machines[0] == {**store.get_run(ids[0]).machine, "host": None}
    assert machines[0]["cores"] == os.cpu_count()
    written = [p.read_text() for p in out.glob("*/run.json")]
    assert sum('"cpu_model"' in t for t in written) == 2 and not any('"host"' in t for t in written)
    assert machines[1] == {
        "cpu_model": "AMD EPYC", "cpu_family": "26", "cpu_model_number": None, "cpu_flags": [],
        "cores": 2, "physical_cores": None, "memory_gb": None, "host": None, "python": None,
    }  # fmt: skip
    assert machines[2:] == [None, None]
    # The results table of the imported runs, through the API of a server on that database.
    client.app.state.store = other
    imported = _table(client, new_ids)
    client.app.state.store = store
    original = _table(client, ids)
    assert _without_ids(imported) == _without_ids(original)
    assert [sorted(r["runs"]) for r in imported["rows"]] == [
        sorted(new_ids[ids.index(i)] for i in r["runs"]) for r in original["rows"]
    ]
    assert imported["rows"][0]["cells"]["heard"]["spl"] > 0  # a table with numbers in it


def test_import_is_idempotent_and_keeps_trajectories_of_the_first_draw_only(store, tmp_path):
    ids = finished_runs(store)
    out = tmp_path / "bundle"
    (bid, *_) = export_runs(store, ids[:1], out)
    with gzip.open(out / bid / "episodes.jsonl.gz", "rt") as f:
        rows = [json.loads(line) for line in f]
    assert {r["split"] for r in rows} == {"test"}  # the val check's record is not exported
    assert len(rows) == 13
    for r in rows:
        kept = r["draw"] == 0 and r["blank"] is None
        assert (r["trajectory"] != []) == kept and (r["shortest_path"] != []) == kept
    # Into the database that holds the run: it is recognised, nothing is added.
    other = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    first = import_bundles(other, out)
    again = import_bundles(other, out)
    assert again.present == first.imported and not again.imported
    assert len(other.list_runs()) == 1 and len(other.episodes(first.imported[bid])) == 13
    # Exported again from the importing database: the same bundle id, and the same bytes in
    # every file (no export time in the gzip headers: a committed bundle re-exported is no diff).
    for gz in (out / bid).glob("*.gz"):
        assert gz.read_bytes()[4:8] == b"\0\0\0\0", gz.name  # the header's MTIME field
    assert export_runs(other, list(first.imported.values()), tmp_path / "b2") == [bid]
    names = sorted(p.name for p in (out / bid).iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b2" / bid).iterdir())
    for name in names:
        assert (out / bid / name).read_bytes() == (tmp_path / "b2" / bid / name).read_bytes(), name
    other.finish(first.imported[bid], "failed")
    with pytest.raises(RunStateError, match="imported from a result bundle"):
        other.resume(first.imported[bid])


def test_bad_bundles_and_unfinished_runs_are_refused_with_the_reason(store, tmp_path):
    ids = finished_runs(store)
    (queued,) = store.create_runs([preset_config("smoke")])
    with pytest.raises(BundleError, match=rf"runs {queued} \(queued\) have not ended"):
        export_runs(store, [ids[0], queued], tmp_path / "x")
    with pytest.raises(BundleError, match="no run with id 999"):
        export_runs(store, [999], tmp_path / "x")
    out = tmp_path / "bundle"
    export_runs(store, ids, out)
    other = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "version": 2}))
    with pytest.raises(BundleError, match="format version 2; this AVNav Lab reads version 1"):
        import_bundles(other, out)
    (out / "manifest.json").write_text(json.dumps(manifest))
    # Runs are imported in the order they were created: break the last one.
    created = {b: json.loads((out / b / "run.json").read_text())["created_at"]
               for b in manifest["runs"]}  # fmt: skip
    broken = max(created, key=created.get)
    with gzip.open(out / broken / "points.csv.gz", "wt") as f:
        f.write("update,env_steps,key,value,wall_time\n1,16,loss,not-a-number,0\n")
    with pytest.raises(BundleError, match="points.csv.gz line 2: value: 'not-a-number' is not"):
        import_bundles(other, out)
    # All or nothing: the runs before the broken one were read, none of them written.
    assert other.list_runs() == []
    # An episode line without a field the record requires: refused by name, nothing written.
    export_runs(store, ids, tmp_path / "good")
    shutil.copy(tmp_path / "good" / broken / "points.csv.gz", out / broken / "points.csv.gz")
    lines = gzip.open(out / broken / "episodes.jsonl.gz", "rt").read().splitlines()
    first = json.loads(lines[0])
    del first["spl"]
    with gzip.open(out / broken / "episodes.jsonl.gz", "wt") as f:
        f.write("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    with pytest.raises(BundleError, match=r"episodes.jsonl.gz line 1: spl: missing"):
        import_bundles(other, out)
    assert other.list_runs() == []
    with pytest.raises(BundleError, match="not a folder"):
        import_bundles(other, tmp_path / "missing")


def test_cli_exports_and_imports(settings, store, tmp_path):
    ids = finished_runs(store)
    out = tmp_path / "cli-bundle"
    avnav = [sys.executable, "-m", "backend"]
    r = subprocess.run([*avnav, "bundle", "export", *map(str, ids[:2]), "--out", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(" -> ") == 2
    r = subprocess.run([*avnav, "bundle", "export", "12345", "--out", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode != 0 and "no run with id 12345" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([*avnav, "bundle", "import", str(out)], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.count("already here as run") == 2, r.stdout + r.stderr
    # A study's finished runs by their tag; a run of it still queued, or archived, is named and
    # left (as the study's verdicts leave them).
    (queued,) = store.create_runs([preset_config("smoke")], tags=["study"])
    store.set_archived(ids[-1], True)
    study = tmp_path / "study"
    r = subprocess.run([*avnav, "bundle", "export", "--tag", "study", "--out", str(study)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert [line.split()[1] for line in r.stdout.splitlines()] == [str(i) for i in ids[:-1]]
    assert f"run {queued} (queued): left, not finished" in r.stderr
    assert f"run {ids[-1]}: left, archived" in r.stderr
    assert len([p for p in study.iterdir() if p.is_dir()]) == len(ids) - 1
    for args, said in ((["--tag", "nobody"], "no run has the tag 'nobody'"),
                       ([], "nothing to export: give run ids")):  # fmt: skip
        r = subprocess.run([*avnav, "bundle", "export", *args, "--out", str(study)],
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_import_into_postgres(store, tmp_path, postgres_server):
    ids = finished_runs(store)
    out = tmp_path / "bundle"
    export_runs(store, ids[:2], out)  # from SQLite
    other = Store(postgres_server.create_database("bundle_import"))
    report = import_bundles(other, out)
    for old in ids[:2]:
        new = report.imported[store.get_run(old).bundle_id]
        assert other.series(new, "val/spl") == store.series(old, "val/spl")
        assert [e.spl for e in other.episodes(new)] == [e.spl for e in store.episodes(old)
                                                       if e.split == "test"]  # fmt: skip


def test_shipped_studies_are_listed_and_imported_once(client, store, tmp_path):
    import dataclasses

    source = Store(f"sqlite:///{tmp_path / 'source.db'}")
    ids = finished_runs(source)
    results = tmp_path / "results"
    export_runs(source, ids[:2], results / "crfn-quick-v1", title="CRFN reproduction study",
                claims="crfn:concat", sounds="unheard")  # fmt: skip
    export_runs(source, ids[2:], results / "crfn-quick-v1")  # more runs: the manifest keeps them
    with pytest.raises(BundleError, match="claims 'crfn-concat': write them as A:B"):
        export_runs(source, ids, tmp_path / "other", claims="crfn-concat")
    (results / "broken").mkdir()
    (results / "broken" / "manifest.json").write_text("{}")  # not offered
    settings = client.app.state.settings
    client.app.state.settings = dataclasses.replace(settings, results_dir=results)
    headers = {"Content-Type": "application/json"}
    try:
        (study,) = client.get("/api/shipped").json()
        assert study == {"name": "crfn-quick-v1", "title": "CRFN reproduction study", "runs": 4,
                         "imported": 0, "tag": "study:crfn-quick-v1", "run_ids": [],
                         "claims": "crfn:concat", "sounds": "unheard"}  # fmt: skip
        r = client.post("/api/shipped/crfn-quick-v1/import", headers=headers)
        assert r.status_code == 200, r.text
        assert r.json()["imported"] == 4 and r.json()["present"] == 0
        runs = client.get("/api/runs", params={"tag": "study:crfn-quick-v1"}).json()["items"]
        assert sorted(x["id"] for x in runs) == r.json()["run_ids"]
        assert all("shipped" in x["tags"] for x in runs)
        again = client.post("/api/shipped/crfn-quick-v1/import", headers=headers).json()
        assert again["imported"] == 0 and again["present"] == 4
        listed = client.get("/api/shipped").json()[0]
        assert listed["imported"] == 4 and listed["run_ids"] == r.json()["run_ids"]
        for name in ("broken", "nope", "%2E%2E"):
            r = client.post(f"/api/shipped/{name}/import", headers=headers)
            assert r.status_code == 404, (name, r.status_code)
        assert client.post("/api/shipped/crfn-quick-v1/import").status_code == 415  # no JSON
    finally:
        client.app.state.settings = settings
