"""The study shipped with AVNav Lab (results/crfn-quick-v1/): its bundles, imported into a
fresh database, give exactly the results table written from the database it trained in."""

import json
import sys
from pathlib import Path

import pytest

from backend.bundles import import_bundles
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
    tex = (tmp_path / "figures" / "results.tex").read_text()
    for row in json.loads((STUDY / "table.json").read_text())["test"]["rows"]:
        assert f"{row['cells']['unheard']['spl']:.1f}" in tex, row["label"]
    with open(tmp_path / "figures" / "trajectories.csv") as f:
        drawn = {(r["episode_id"], r["method"]) for r in csv.DictReader(f)}
    episodes = {e for e, _ in drawn}
    assert len(episodes) == EPISODES
    assert {m for _, m in drawn} == {"AV-Nav (concat)", "CRFN (β=0.2)"}
    assert len(drawn) == 2 * EPISODES  # each episode walked by both
