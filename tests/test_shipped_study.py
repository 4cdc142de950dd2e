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
