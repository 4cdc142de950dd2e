"""The study shipped with AVNav Lab (results/crfn-quick-v1/): its bundles, imported into a
fresh database, give exactly the results table written from the database it trained in."""

import json
import shutil
import sys
from pathlib import Path

import pytest

from backend.bundles import import_bundles, read_manifest
from backend.store import Store

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "results" / "crfn-quick-v1"
sys.path.insert(0, str(ROOT / "scripts"))

pytestmark = pytest.mark.skipif(
    not (STUDY / "table.json").exists(), reason="the study has no finished run shipped yet"
)


def test_the_shipped_bundles_reproduce_the_study_s_table(tmp_path):
    from study_table import study_table

    store = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    report = import_bundles(store, STUDY)
    assert report.imported and not report.present
    got = json.loads(json.dumps(study_table(store, "study:crfn-quick-v1"), sort_keys=True))
    assert got == json.loads((STUDY / "table.json").read_text())


def test_the_study_s_figures_and_tables_come_from_its_bundles(tmp_path):
    """scripts/study_figures.py on the imported bundles: every figure and table the study
    lists, the table's numbers those of table.json, the trajectory grid CRFN against AV-Nav
    on the same test episodes."""
    import csv

    from study_figures import EPISODES, study_runs, write_figures

    store = Store(f"sqlite:///{tmp_path / 'fresh.db'}")
    import_bundles(store, STUDY)
    runs = study_runs(store, "study:crfn-quick-v1")
    written = write_figures(store, runs, tmp_path / "figures", ["pdf"])
    names = {p.name for p in written}
    assert {"betas.pdf", "val-spl-unheard.pdf", "trajectories.pdf", "results.tex"} <= names
    sounds = {r.config["sounds"] for r in runs}
    assert {n for n in names if n.startswith("val-spl-") and n.endswith(".pdf")} == {
        f"val-spl-{s}.pdf" for s in sounds
    }  # one learning-curve figure per sound set, never the two tasks' runs in one band
    assert all(p.read_bytes().startswith(b"%PDF") for p in written if p.suffix == ".pdf")
    # Each figure's notes in a caption file beside it, not in the figure.
    caption = (tmp_path / "figures" / "val-spl-unheard.caption.txt").read_text()
    assert caption.startswith("val SPL against frames, unheard sounds;") and "95 %" in caption
    tex = (tmp_path / "figures" / "results.tex").read_text()
    for row in json.loads((STUDY / "table.json").read_text())["test"]["rows"]:
        assert f"{row['cells']['unheard']['spl']:.1f}" in tex, row["label"]
    with open(tmp_path / "figures" / "trajectories.csv") as f:
        drawn = {(r["episode_id"], r["method"]) for r in csv.DictReader(f)}
    episodes = {e for e, _ in drawn}
    assert len(episodes) == EPISODES
    assert {m for _, m in drawn} == {"AV-Nav", "CRFN"}  # the paper's names
    assert len(drawn) == 2 * EPISODES  # each episode walked by both


@pytest.fixture(scope="module")
def imported_db(tmp_path_factory):
    """A database file holding the shipped bundles; each test works on its own copy."""
    path = tmp_path_factory.mktemp("shipped") / "study.db"
    import_bundles(Store(f"sqlite:///{path}"), STUDY)
    return path


def copy_of(db: Path, tmp_path: Path) -> Store:
    import sqlite3

    # SQLite's backup reads through the write-ahead log, which a plain file copy would miss.
    with sqlite3.connect(db) as src, sqlite3.connect(tmp_path / "copy.db") as dst:
        src.backup(dst)
    return Store(f"sqlite:///{tmp_path / 'copy.db'}")


def lose_last_runs(store: Store, tmp_path: Path, count: int) -> tuple[int, Path]:
    """A machine that lost the newest ``count`` runs, database and bundles both (once the whole
    plan has shipped there would be nothing left to queue): deletes them from ``store`` and
    returns how many runs stay and a bundle folder without them."""
    runs = sorted(store.list_runs(), key=lambda r: r.id)
    lost = runs[len(runs) - count :]
    for run in lost:
        store.delete(run.id)
    folder = tmp_path / "bundles"
    folder.mkdir()
    manifest = read_manifest(STUDY)
    gone = {r.bundle_id for r in lost}
    manifest["runs"] = [b for b in manifest["runs"] if b not in gone]
    (folder / "manifest.json").write_text(json.dumps(manifest))
    for bundle in manifest["runs"]:  # copies: an import follows no link inside a bundle
        shutil.copytree(STUDY / bundle, folder / bundle)
    return len(runs) - count, folder


def test_restore_queues_the_rest_of_the_plan_in_its_order_with_the_study_s_settings(
    imported_db, tmp_path
):
    import study_restore as sr

    store = copy_of(imported_db, tmp_path)
    shipped = sorted(store.list_runs(), key=lambda r: r.id)
    plan = sr.plan()
    assert len(plan) == 24 and len({p[1:] for p in plan}) == 24
    # The shipped runs are the plan's first runs, in its order (ids 1, 2, ...).
    assert [(r.id, r.sounds, r.fusion, r.seed) for r in shipped] == [
        (i + 1, *plan[i][1:]) for i in range(len(shipped))
    ]
    kept, bundles = lose_last_runs(store, tmp_path, 2)
    ids = sr.restore(store, bundles)
    assert len(ids) == len(plan) - kept
    gate = store.get_run(1).config
    for run_id, (_, sounds, fusion, seed) in zip(ids, plan[kept:], strict=True):
        run = store.get_run(run_id)
        assert (run.status, run.sounds, run.fusion, run.seed) == ("queued", sounds, fusion, seed)
        assert run.tags == [sr.TAG]
        differing = {k for k in gate if gate[k] != run.config[k]}
        assert differing <= {"seed", "fusion", "sounds"}
    assert sr.restore(store, bundles) == []  # run again: the plan is whole, nothing more queued


def test_restore_refuses_settings_that_are_not_the_study_s(imported_db, tmp_path, monkeypatch):
    import study_restore as sr

    store = copy_of(imported_db, tmp_path)
    before, bundles = lose_last_runs(store, tmp_path, 1)
    monkeypatch.setitem(sr.SETTINGS, "test_draws", 2)
    with pytest.raises(SystemExit, match=r"test_draws was 3, now 2"):
        sr.restore(store, bundles)
    assert len(store.list_runs()) == before  # nothing queued


def test_the_heard_verdict_s_permutation_p_is_the_smallest_3_vs_3_seeds_allow(imported_db):
    """Welch's p of CRFN - concat on heard is 0.009 with 2.1 degrees of freedom; the exact
    permutation test over the 3 vs 3 seeds cannot go below 2 / 20 relabellings."""
    from backend.study import Claim, family, markdown, study_runs

    store = Store(f"sqlite:///{imported_db}")
    runs = study_runs(store, "study:crfn-quick-v1", "heard")
    (result,) = family(store, runs, [Claim.parse("crfn:concat")])
    assert (result["n_a"], result["n_b"]) == (3, 3)
    assert result["p"] == pytest.approx(0.0092, abs=5e-4)
    assert result["p_permutation"] == pytest.approx(0.1)
    assert result["permutation"] == {"p": pytest.approx(0.1), "exact": True,
                                     "relabellings": 20, "error": 0.0}  # fmt: skip
    assert result["p_mann_whitney"] == pytest.approx(0.1)
    assert "| 0.1 | 0.1 |" in markdown([result])
    assert result["sentence"].endswith(
        "permutation p = 0.1 (all 20 relabellings), Mann-Whitney p = 0.1"
    )


def test_the_review_s_numbers_are_the_bundles(imported_db):
    """docs/STUDY.md's review quotes scripts/study_review.py's tables as they come out of the
    shipped bundles: a change of the statistics or of the bundles shows here."""
    from study_review import markdown, review

    tables = markdown(review(Store(f"sqlite:///{imported_db}")))
    assert tables in (ROOT / "docs" / "STUDY.md").read_text()
    assert (
        "| crfn - concat (heard) | -8.4 [-12.0, -4.7] | 3 vs 3 | 0.00924 (2.1) | 0.1 (of 20)"
        in (tables)
    )


def test_the_study_s_curves_export_is_what_the_compare_page_draws(imported_db, tmp_path):
    """On the study's own runs (the unheard CRFN and AV-Nav seeds: eight val checks each, and
    their beta and training curves of every update), the curves CSV's smoothed numbers are
    those the Compare page computes with series.ts from its own requests (issue 43)."""
    from fastapi.testclient import TestClient
    from page_series import assert_export_is_the_page, compile_series

    from backend.api.app import create_app
    from backend.settings import load_settings

    copy_of(imported_db, tmp_path)  # tmp_path/copy.db
    env = {"AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'copy.db'}", "AVNAV_VIEWER_PORT": "off",
           "AVNAV_RUNS": str(tmp_path / "runs"), "AVNAV_ALLOWED_HOSTS": "testserver"}  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        mp.delenv("AVNAV_TOKEN", raising=False)
        settings = load_settings()
    folder = compile_series(tmp_path / "series")
    with TestClient(create_app(settings)) as client:
        runs = client.app.state.store.list_runs("finished")
        chosen = [r.id for r in runs if r.config["sounds"] == "unheard"
                  and r.config["fusion"] in ("crfn", "concat")]  # fmt: skip
        assert len(chosen) >= 6
        for key, axis in (("val/spl", "env_steps"), ("fusion/beta_v", "update")):
            assert assert_export_is_the_page(client, folder, chosen, key, axis, 0.6) > 50
