"""The sweep view through the API: a 3-value x 2-seed beta_init sweep's numbers, the metric
choice, errors, the list, the sweep presets and the figure exports."""

import csv
import io
import json
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy import stats
from sweep_data import TEST_SPL, beta_sweep, make_sweep, two_field_sweep


@pytest.fixture
def sweeps(store):
    return beta_sweep(store), two_field_sweep(store)


def test_a_beta_init_sweep_reads_per_value_with_student_t_intervals(client, sweeps):
    (sweep_id, ids), _ = sweeps
    view = client.get(f"/api/sweeps/{sweep_id}").json()
    assert view["fields"] == ["beta_init"] and view["metric"] == "test_spl"
    assert view["scored"] == 6 and len(view["runs"]) == 6
    scores = {r["id"]: r["metric"] for r in view["runs"]}
    # Runs best first, each scored by its latest test checkpoint's episodes (not the older one).
    assert [r["metric"] for r in view["runs"]] == sorted(scores.values(), reverse=True)
    (field,) = view["per_field"]
    assert [v["value"] for v in field["values"]] == [0.1, 0.2, 0.3]
    for v in field["values"]:
        seeds = [100 * np.mean(TEST_SPL[(v["value"], s)]) for s in (0, 1)]
        assert sorted(p["metric"] for p in v["points"]) == pytest.approx(sorted(seeds))
        assert v["n"] == 2 and v["mean"] == pytest.approx(np.mean(seeds))
        low, high = stats.t.interval(0.95, 1, loc=np.mean(seeds), scale=stats.sem(seeds))
        assert (v["low"], v["high"]) == pytest.approx((low, high))
        assert v["half"] == pytest.approx((high - low) / 2)
    assert view["overall"]["n"] == 6


def test_the_metric_is_chosen_and_a_bad_one_or_sweep_is_refused(client, sweeps):
    (sweep_id, _), _ = sweeps
    val = client.get(f"/api/sweeps/{sweep_id}", params={"metric": "val_spl"}).json()
    assert val["metric_label"] == "last val SPL"
    first = val["per_field"][0]["values"][0]  # the last val/spl point: half the test mean
    test_means = [np.mean(TEST_SPL[(0.1, s)]) for s in (0, 1)]
    assert first["mean"] == pytest.approx(50 * np.mean(test_means))
    bad = client.get(f"/api/sweeps/{sweep_id}", params={"metric": "spl"})
    assert bad.status_code == 422 and bad.json()["problems"][0]["field"] == "metric"
    assert client.get("/api/sweeps/999").status_code == 404
    assert client.get("/api/sweeps/-1").status_code == 404  # only digits route to a sweep
    assert client.get("/api/sweeps/null").status_code == 404
    assert client.get("/api/export/figures/sweep.pdf", params={"sweep": 999}).status_code == 404


def test_sweeps_are_listed_with_their_fields_and_runs(client, sweeps, store):
    (beta, _), (two, _) = sweeps
    listed = client.get("/api/sweeps").json()
    assert [(s["id"], s["fields"], s["runs"], s["finished"]) for s in listed] == [
        (two, ["beta_init", "lr"], 4, 4),
        (beta, ["beta_init"], 6, 6),
    ]
    presets = {p["name"]: p for p in client.get("/api/sweeps/presets").json()}
    assert presets["beta_init"]["grid"] == {"beta_init": [0.1, 0.2, 0.3]}
    assert presets["beta_init"]["preset"] == "replica-depth-crfn"
    # A queued run has no score: listed last, in no point.
    queued = client.post("/api/sweeps", json={"preset": "smoke", "grid": {"beta_init": [0.1]}})
    view = client.get(f"/api/sweeps/{queued.json()['sweep_id']}").json()
    assert view["runs"][0]["metric"] is None and view["per_field"][0]["values"][0]["n"] == 0
    assert client.get(f"/api/export/figures/sweep.svg?sweep={view['id']}").status_code == 409


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} (poppler-utils) is not installed")
    return path


def test_the_sweep_figure_exports_as_the_view_says(client, sweeps, tmp_path):
    (beta, _), (two, _) = sweeps
    for sweep_id in (beta, two):
        url = "/api/export/figures/sweep.{}"
        pdf = client.get(url.format("pdf"), params={"sweep": sweep_id})
        assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF")
        assert pdf.content == client.get(url.format("pdf"), params={"sweep": sweep_id}).content
        (tmp_path / "s.pdf").write_bytes(pdf.content)
        fonts = subprocess.run([_tool("pdffonts"), str(tmp_path / "s.pdf")], capture_output=True,
                               text=True, check=True).stdout.splitlines()[2:]  # fmt: skip
        assert fonts and not [f for f in fonts if "Type 3" in f], fonts
        svg = client.get(url.format("svg"), params={"sweep": sweep_id})
        texts = [
            e.text for e in ET.fromstring(svg.content).iter("{http://www.w3.org/2000/svg}text")
        ]
        assert "beta_init" in texts and "0.3" in texts  # text stays text (an axis' label, tick)
        assert ("lr" in texts) == (sweep_id == two)
        assert client.get(url.format("png"), params={"sweep": sweep_id}).content[:4] == b"\x89PNG"
    view = client.get(f"/api/sweeps/{beta}").json()
    rows = list(csv.DictReader(io.StringIO(client.get(
        "/api/export/figures/sweep.csv", params={"sweep": beta}).text)))  # fmt: skip
    means = [r for r in rows if r["row"] == "mean"]
    assert [float(r["mean"]) for r in means] == pytest.approx(
        [v["mean"] for v in view["per_field"][0]["values"]]
    )
    assert [float(r["low"]) for r in means] == pytest.approx(
        [v["low"] for v in view["per_field"][0]["values"]]
    )
    assert len([r for r in rows if r["row"] == "point"]) == 6


def test_the_cli_queues_a_sweep_preset_and_reads_a_sweep(settings, sweeps, capsys):
    """`avnav submit --sweep-preset beta_init-smoke` queues its 3 x 2 runs as one sweep, and
    `avnav sweep ID` prints the numbers GET /api/sweeps/ID gives (same database)."""
    from backend import cli, sweep_view

    (beta, _), _ = sweeps
    assert cli.main(["sweep", str(beta), "--json"]) == 0
    view = json.loads(capsys.readouterr().out)
    assert [v["mean"] for v in view["per_field"][0]["values"]] == pytest.approx([45, 65, 35])
    assert cli.main(["sweep", str(beta)]) == 0
    assert "0.2    65.0 [" in capsys.readouterr().out
    assert cli.main(["submit", "--sweep-preset", "beta_init-smoke", "--json"]) == 0
    ids = json.loads(capsys.readouterr().out)
    assert len(ids) == 6
    assert cli.main(["sweep", str(beta + 2), "--json"]) == 0  # the third sweep: the preset's
    queued = json.loads(capsys.readouterr().out)
    assert queued["name"] == "beta_init-smoke" and queued["grid"] == {"beta_init": [0.1, 0.2, 0.3]}
    assert sorted(r["id"] for r in queued["runs"]) == ids
    assert cli.main(["sweep", "999"]) != 0
    assert "sweep 999 does not exist" in capsys.readouterr().err
    # The CLI offers every metric the API takes.
    parser = cli.build_parser(cli.add_backend_commands)
    for metric in sweep_view.METRICS:
        assert parser.parse_args(["sweep", "1", "--metric", metric]).metric == metric


def test_every_sweep_preset_expands_and_an_integer_grid_value_finds_its_float_runs(client, store):
    from backend.sweeps import base_config, count_runs, expand
    from trainer.presets import SWEEP_PRESETS

    for name, p in SWEEP_PRESETS.items():
        configs = expand(base_config(p["preset"], {}), p["grid"], p["seeds"])
        assert len(configs) == count_runs(p["grid"], p["seeds"]) == 3 * p["seeds"], name
        assert sorted({c.beta_init for c in configs}) == [0.1, 0.2, 0.3], name
    # beta_init=1 on the command line is the int 1; the run's config says 1.0.
    sweep_id, ids = make_sweep(store, "smoke", {"beta_init": [1, 0.5]}, 1, "ints", lambda c: [0.4])
    view = client.get(f"/api/sweeps/{sweep_id}").json()
    (field,) = view["per_field"]
    assert [(v["value"], v["n"]) for v in field["values"]] == [(0.5, 1), (1, 1)]
    assert sorted(r["values"]["beta_init"] for r in view["runs"]) == [0.5, 1]
    assert (
        repr(next(r for r in view["runs"] if r["values"]["beta_init"] == 1)["values"]["beta_init"])
        == "1"
    )
