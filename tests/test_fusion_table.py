"""Adding a fusion is one module and one row of trainer/fusions.py: the schema, the presets, the
method labels, the dashboard's table and a training run all see it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[1]

DUMMY_MODULE = """
import torch
from torch import nn


class GatedSum(nn.Module):
    def __init__(self, size, beta_init=0.2):
        super().__init__()
        self.gate = nn.Linear(2 * size, size)
        self.output_size = size

    def forward(self, v, a):
        g = torch.sigmoid(self.gate(torch.cat([v, a], dim=-1)))
        return g * v + (1 - g) * a
"""

SCRIPT = """
import json, sys
from trainer.fusions import FUSIONS, FusionSpec

FUSIONS["gated-sum"] = FusionSpec(
    "dummy_fusion:GatedSum", "Gated sum (b={beta_init})", learns_betas=False,
    params=("beta_init",), in_paper=True,
)

from backend.aggregate import method_label
from trainer.config import RunConfig
from trainer.presets import PRESETS, preset_config
from trainer.tracking import JsonlSink
from trainer.train import train

enum = RunConfig.model_json_schema()["properties"]["fusion"]["enum"]
config = preset_config("smoke", fusion="gated-sum", num_updates=2)
result = train(config, sys.argv[1], JsonlSink(sys.argv[1]))
print(json.dumps({
    "enum": enum,
    "presets": sorted(n for n, p in PRESETS.items() if p["config"].get("fusion") == "gated-sum"),
    "label": method_label(config.model_dump()),
    "status": result.status,
    "update": result.update,
}))
"""


def test_a_new_fusion_is_one_module_and_one_row(tmp_path):
    (tmp_path / "dummy_fusion.py").write_text(textwrap.dedent(DUMMY_MODULE))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "run")],
        env=env, capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert "gated-sum" in seen["enum"]
    # Table 1-style presets: paper scale (heard, unheard) on Replica and MP3D
    assert "replica-depth-gated-sum" in seen["presets"]
    assert "mp3d-depth-gated-sum-unheard" in seen["presets"]
    assert seen["label"] == "Gated sum (b=0.2)"
    assert (seen["status"], seen["update"]) == ("finished", 2)


def test_the_dashboard_reads_the_fusion_table(client: TestClient):
    from trainer.fusions import FUSIONS

    r = client.get("/api/fusions")
    assert r.status_code == 200
    rows = {f["name"]: f for f in r.json()}
    assert list(rows) == list(FUSIONS)
    assert rows["crfn"]["learns_betas"] is True and rows["concat-ln"]["learns_betas"] is False
    assert rows["crfn"]["params"] == ["beta_init", "interaction_layers"]
    assert client.get("/api/config/schema").json()["properties"]["fusion"]["enum"] == list(FUSIONS)


def test_a_run_says_its_method_and_whether_it_learns_betas(client: TestClient):
    cases = [
        ({"fusion": "crfn", "beta_init": 0.3}, "CRFN (β=0.3)", True),
        ({"fusion": "concat-ln"}, "concat + LayerNorm", False),
        ({"fusion": "crfn-nofc"}, "CRFN w/o fusion controller", False),
        ({"fusion": "crfn-fixed", "beta_init": 0.1}, "CRFN, β fixed at 0.1", False),
        ({"fusion": "concat-matched"}, "concat with CRFN's parameters", False),
        ({"fusion": "concat", "audio": False}, "depth only", False),
    ]
    for config, method, betas in cases:
        r = client.post("/api/runs", json={"preset": "smoke", "config": config})
        assert r.status_code == 201, r.text
        run = client.get(f"/api/runs/{r.json()['ids'][0]}").json()
        assert (run["method"], run["learns_betas"]) == (method, betas)
