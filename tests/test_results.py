"""Seed aggregation, the results table and the paper exports, through the API."""

import csv
import io
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import episode_row
from PIL import Image

from backend import export
from backend.store import Store
from trainer import stats
from trainer.presets import preset_config


@pytest.fixture
def runs(store: Store):
    """Two CRFN seeds (one stops early), two concat seeds, and one CRFN run on unheard."""
    configs = [
        preset_config("smoke", seed=0),
        preset_config("smoke", seed=1),
        preset_config("smoke", fusion="concat", seed=0),
        preset_config("smoke", fusion="concat", seed=1),
        preset_config("smoke", sounds="unheard", seed=0),
    ]
    ids = store.create_runs(configs)
    for i, run in enumerate(ids):
        last = 6 if i == 1 else 10
        rows = []
        for u in range(1, last + 1):
            rows += [
                (u, 16 * u, "fusion/beta_v", 0.2 + 0.01 * u + 0.1 * i),
                (u, 16 * u, "fusion/beta_a", 0.2 - 0.01 * u),
                (u, 16 * u, "val/spl", 0.1 * i),
            ]
        store.add_points(run, rows)
        spls = {0: [0.5, 0.7], 1: [0.6, 0.8], 2: [0.2, 0.4], 3: [0.3, 0.1], 4: [0.9, 0.9]}[i]
        store.add_episodes(
            run,
            [
                episode_row(str(k), spl, sounds=configs[i].sounds, scene_id="tiny-000", split=split)
                for split in ("val", "test")
                for k, spl in enumerate(spls)
            ],  # fmt: skip
        )
    return ids


def test_curves_are_grouped_by_config_minus_seed(client, runs):
    r = client.get(
        "/api/aggregate/curves",
        params={"runs": ",".join(map(str, runs)), "key": "fusion/beta_v", "points": 10},
    )
    data = r.json()
    assert data["band"] == "std" and "standard deviation" in data["band_meaning"]
    by_label = {g["label"]: g for g in data["groups"]}
    crfn = by_label["CRFN (β=0.2) (sounds=heard)"]
    assert crfn["runs"] == runs[:2] and crfn["x"] == list(range(1, 11))
    # Updates 1..6: both seeds (0.2 + 0.01u and 0.3 + 0.01u); 7..10 only seed 0.
    assert crfn["n"] == [2] * 6 + [1] * 4
    assert np.allclose(crfn["mean"][:6], [0.25 + 0.01 * u for u in range(1, 7)])
    assert np.allclose(np.array(crfn["upper"][:6]) - crfn["mean"][:6], np.std([0.2, 0.3], ddof=1))
    assert np.allclose(crfn["mean"][6:], [0.2 + 0.01 * u for u in range(7, 11)])
    assert crfn["upper"][9] == crfn["lower"][9]  # one run: no band
    ci = client.get(
        "/api/aggregate/curves",
        params={"runs": ",".join(map(str, runs[:2])), "key": "fusion/beta_v", "band": "ci95"},
    ).json()
    assert "95" in ci["band_meaning"]
    half = ci["groups"][0]["upper"][0] - ci["groups"][0]["mean"][0]
    assert half == pytest.approx(12.706 * 0.0707107 / np.sqrt(2), rel=1e-3)  # t(0.975, 1)
    assert client.get("/api/aggregate/curves?runs=1&key=a&band=iqr").status_code == 422


def test_bands_of_a_fraction_stop_at_its_range(client, runs):
    """Two seeds of val SPL 0.0 and 0.1: the Student-t band (t = 12.7) would reach -0.59, where
    no run's SPL can be; it stops at 0, its upper side is kept. beta_v is no fraction: uncut."""
    params = {"runs": ",".join(map(str, runs[:2])), "band": "ci95", "points": 6}
    spl = client.get("/api/aggregate/curves", params={**params, "key": "val/spl"}).json()
    (g,) = spl["groups"]
    assert spl["band_meaning"].endswith("cut at [0, 1]")
    half = 12.706 * np.std([0.0, 0.1], ddof=1) / np.sqrt(2)
    assert g["mean"][0] == pytest.approx(0.05)
    assert g["lower"][0] == 0.0 and g["upper"][0] == pytest.approx(0.05 + half, rel=1e-3)
    beta = client.get("/api/aggregate/curves", params={**params, "key": "fusion/beta_v"}).json()
    (b,) = beta["groups"]
    assert b["lower"][0] == pytest.approx(b["mean"][0] - half, rel=1e-3) and b["lower"][0] < 0
    assert not beta["band_meaning"].endswith("cut at [0, 1]")


def test_a_fraction_logged_in_percent_keeps_its_band(client, store):
    """A val SPL logged in percent (values past 1) is no fraction: its band is not cut."""
    ids = store.create_runs([preset_config("smoke", seed=s) for s in (0, 1)])
    for run, spl in zip(ids, (40.0, 60.0), strict=True):
        store.add_points(run, [(u, 16 * u, "val/spl", spl) for u in (1, 2)])
    params = {"runs": ",".join(map(str, ids)), "key": "val/spl", "band": "std"}
    data = client.get("/api/aggregate/curves", params=params).json()
    (g,) = data["groups"]
    sd = np.std([40.0, 60.0], ddof=1)
    assert g["lower"][0] == pytest.approx(50 - sd) and g["upper"][0] == pytest.approx(50 + sd)
    assert not data["band_meaning"].endswith("cut at [0, 1]")


def test_a_run_that_numbered_no_checkpoint_says_so(client, store: Store):
    """Episodes logged without a checkpoint (a script's ``log_episode`` without
    ``checkpoint=``): scored all the same, their checkpoint null, not update 0."""
    from conftest import make_record

    (run,) = store.create_runs([preset_config("smoke")])
    for i, spl in enumerate((0.5, 0.7)):
        row = make_record(episode_id=str(i), split="test", spl=spl).to_dict()
        store.add_episodes(run, [{**row, "kind": "eval", "update": 3, "env_steps": 48}])
    store.finish(run, "finished")
    table = client.get("/api/aggregate/table", params={"runs": run}).json()
    (cell,) = [c for r in table["rows"] for c in r["cells"].values() if c is not None]
    assert cell["checkpoints"] == [None] and cell["spl"] == pytest.approx(60.0)
    result = client.get(f"/api/runs/{run}").json()["result"]
    assert result["checkpoint"] is None and result["episodes"] == 2
    # The run page's panel files them under the update they were logged at (not 0).
    (check,) = client.get(f"/api/runs/{run}/evaluations", params={"split": "test"}).json()
    assert check["update"] == 3 and check["checkpoint"] is None and check["episodes"] == 2
    # A numbered evaluation of the same episodes at that update is a row of its own, not
    # averaged with them as if they were more draws.
    row = make_record(episode_id="0", split="test", spl=0.1, checkpoint_update=3).to_dict()
    store.add_episodes(run, [{**row, "kind": "eval", "update": 3, "env_steps": 48}])
    rows = client.get(f"/api/runs/{run}/evaluations", params={"split": "test"}).json()
    assert [(r["update"], r["checkpoint"], r["episodes"]) for r in rows] == [
        (3, 3, 1),
        (3, None, 2),
    ]
    assert rows[0]["spl"] == pytest.approx(10.0) and rows[1]["spl"] == pytest.approx(60.0)


def test_results_table_in_the_papers_layout(client, runs):
    table = client.get("/api/aggregate/table", params={"runs": ",".join(map(str, runs))}).json()
    rows = {r["label"]: r for r in table["rows"]}
    crfn, concat = rows["CRFN (β=0.2)"], rows["AV-Nav (concat)"]
    assert crfn["runs"] == [runs[0], runs[1], runs[4]]  # heard and unheard in one row
    heard = crfn["cells"]["heard"]
    assert heard["n"] == 2 and heard["spl"] == pytest.approx(65.0)  # seeds 60 and 70
    # Student t with 1 degree of freedom (12.7), not the normal 1.96.
    assert heard["spl_ci95"] == pytest.approx(12.7062 * np.std([60, 70], ddof=1) / np.sqrt(2))
    assert heard["over"] == "seeds" and heard["note"] is None
    assert (heard["episodes"], heard["draws"], heard["checkpoints"]) == ([2], [1], [2, 2])
    assert heard["spl_iqm"] == pytest.approx(65.0) and heard["spl_iqm_low"] <= 65.0
    unheard = crfn["cells"]["unheard"]
    assert unheard["spl"] == pytest.approx(90.0) and unheard["n"] == 1
    assert unheard["over"] == "episodes" and unheard["note"] == "1 seed: interval over episodes"
    assert table["split"] == "test" and "best val checkpoint" in table["protocol"]
    assert (
        concat["cells"]["heard"]["spl"] == pytest.approx(25.0) and "unheard" not in concat["cells"]
    )
    tex = client.get(
        "/api/export/tables/results.tex", params={"runs": ",".join(map(str, runs))}
    ).text
    assert tex.count("\\begin{tabular}") == tex.count("\\end{tabular}") == 1
    for rule in ("\\toprule", "\\midrule", "\\bottomrule"):
        assert tex.count(rule) == 1
    line = next(x for x in tex.splitlines() if x.startswith("CRFN"))
    # The paper's names; the best heard SPL in bold; heard SR 100.0 in both rows: a tie, no
    # bold (the one bold 100.0 is the unheard SR, measured in that row only).
    assert line.startswith("CRFN & \\textbf{65.0}{\\scriptsize$\\pm$")
    assert "& 100.0{\\scriptsize$\\pm$0.0} &" in line and tex.count("textbf{100.0}") == 1
    # One seed: marked; the only unheard row measured: its column's best.
    assert "& \\textbf{90.0}{\\scriptsize$\\pm$0.0$^\\dagger$}" in line
    concat_line = next(x for x in tex.splitlines() if x.startswith("AV-Nav"))
    assert concat_line.startswith("AV-Nav & 25.0{\\scriptsize$\\pm$")  # not the best: plain
    assert "\\label{tab:results}" in tex
    caption = next(x for x in tex.splitlines() if x.startswith("\\caption"))
    assert "test episodes of each run's best val checkpoint" in caption
    assert "one seed: the interval is over episodes" in caption
    assert "%" not in caption.replace("\\%", "")  # escaped: pdflatex would stop
    assert line.count("&") == 6 and line.endswith("\\\\")
    body = client.get("/api/export/tables/results.csv", params={"runs": ",".join(map(str, runs))})
    rows_csv = list(csv.DictReader(io.StringIO(body.text)))
    assert float(rows_csv[0]["heard_spl"]) == heard["spl"]
    assert body.headers["content-type"].startswith("text/csv")


def test_the_export_smooths_as_the_dashboard_does(client, runs):
    """The same debiased EMA as series.ts (the literal cases of frontend/tests/series.test.ts),
    applied to the exported curves' mean and band edges when the Compare page asks."""
    from backend.export import ema

    assert ema([1, 2, 3], 0) == [1, 2, 3]
    assert ema([0, 1], 0.5) == pytest.approx([0, 2 / 3])
    out = ema([2, None, 2, float("nan"), 4], 0.5)
    assert out[1] is None and out[3] is None and out[4] == pytest.approx(2.75 / 0.875)
    # By x (frontend/tests/series.test.ts has the same cases): uneven points decay by distance.
    assert ema([0, 1, 1], 0.5, [0, 1, 3]) == pytest.approx(
        [0, 0.5401880482872456, 0.857142857142857]
    )
    assert ema([1, 3, 5, 7], 0.6, [0, 10, 20, 30]) == pytest.approx(ema([1, 3, 5, 7], 0.6))
    ids = ",".join(map(str, runs[:2]))
    params = {"runs": ids, "keys": "fusion/beta_v"}

    def rows(**extra):
        r = client.get("/api/export/figures/curves.csv", params={**params, **extra})
        assert r.status_code == 200, r.text
        return list(csv.DictReader(io.StringIO(r.text)))

    def column(rows, name, **where):
        return [float(r[name]) for r in rows if all(r[k] == v for k, v in where.items())]

    smooth = rows(smooth=0.6)
    # Each run's measured points, smoothed by x over them: seed 0 has updates 1..10, seed 1
    # 1..6, beta_v 0.2 + 0.01 u + 0.1 i.
    for i, run in enumerate(runs[:2]):
        steps = column(smooth, "step", run=str(run), kind="run")
        values = column(smooth, "value", run=str(run), kind="run")
        assert steps == list(range(1, 11 if i == 0 else 7))
        assert values == pytest.approx([0.2 + 0.01 * u + 0.1 * i for u in steps])
        assert column(smooth, "smoothed", run=str(run), kind="run") == pytest.approx(
            ema(values, 0.6, steps)
        )
    # The group: the mean at each measured step over the runs measured there (n), smoothed
    # by x; both band edges alike.
    steps = column(smooth, "step", kind="mean")
    mean = column(smooth, "value", kind="mean")
    assert steps == list(range(1, 11)) and column(smooth, "n", kind="mean") == [2] * 6 + [1] * 4
    assert mean == pytest.approx([0.25 + 0.01 * u for u in range(1, 7)]
                                 + [0.2 + 0.01 * u for u in range(7, 11)])  # fmt: skip
    assert column(smooth, "smoothed", kind="mean") == pytest.approx(ema(mean, 0.6, steps))
    upper = column(smooth, "upper", kind="mean")
    assert column(smooth, "smoothed_upper", kind="mean") == pytest.approx(ema(upper, 0.6, steps))
    raw = rows()
    assert column(raw, "smoothed", kind="mean") == column(raw, "value", kind="mean") == mean
    assert (
        client.get("/api/export/figures/curves.csv", params={**params, "smooth": 1}).status_code
        == 422
    )


def test_figures_are_valid_files_showing_the_series(client, runs):
    ids = ",".join(map(str, runs))
    pdf = client.get("/api/export/figures/betas.pdf", params={"runs": ids})
    assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF")
    svg = client.get("/api/export/figures/betas.svg", params={"runs": ids})
    root = ET.fromstring(svg.content)
    assert root.tag.endswith("svg") and "β" in svg.text  # text stays text
    # Exactly a column (3.3 in) or the page (7 in) wide at 300 dpi: set at their natural size.
    for width, pixels in (("column", 990), ("page", 2100), ("one", 990), ("two", 2100)):
        png = client.get("/api/export/figures/curves.png", params={"runs": ids, "width": width})
        image = Image.open(io.BytesIO(png.content))
        assert image.format == "PNG" and image.size[0] == pixels, width
    assert 1.5 * 300 < image.size[1] < 3 * 300  # a row of panels (heard, unheard) and a legend
    assert client.get(f"/api/export/figures/curves.png?runs={ids}&width=wide").status_code == 422
    table = client.get("/api/export/figures/betas.csv", params={"runs": ids}).text
    rows = list(csv.DictReader(io.StringIO(table)))
    # One panel per sound condition, each with both weights; the methods by the paper's names.
    series = {(r["panel"], r["sounds"], r["series"]) for r in rows}
    assert series == {("tiny", s, k) for s in ("heard", "unheard") for k in export.BETA_KEYS}
    assert {r["group"] for r in rows} == {"CRFN"}
    beta_v = [
        r
        for r in rows
        if (r["series"], r["sounds"], r["kind"]) == ("fusion/beta_v", "heard", "mean")
    ]
    assert float(beta_v[0]["value"]) == pytest.approx(0.26) and beta_v[0]["n"] == "2"
    grid = client.get(
        "/api/export/figures/trajectories.png",
        params={"runs": f"{runs[0]},{runs[2]}", "episodes": "0,1"},
    )
    assert grid.status_code == 200 and Image.open(io.BytesIO(grid.content)).format == "PNG"
    steps = list(
        csv.DictReader(
            io.StringIO(
                client.get(
                    "/api/export/figures/trajectories.csv",
                    params={"runs": f"{runs[0]},{runs[2]}", "episodes": "0"},
                ).text
            )
        )
    )
    assert {r["spl"] for r in steps} == {"0.5", "0.2"} and len(steps) == 4


def test_export_errors_say_what_is_wrong(client, runs):
    concat = f"{runs[2]}"
    # Well-formed, but not for these runs or this figure: a 409 (a 422 breaks the document).
    r = client.get("/api/export/figures/betas.pdf", params={"runs": concat})
    assert r.status_code == 409 and "CRFN" in r.json()["detail"]
    r = client.get("/api/export/figures/trajectories.pdf", params={"runs": concat})
    assert r.status_code == 409 and "episode" in r.json()["detail"]
    more = client.app.state.store.create_runs([preset_config("smoke", seed=s) for s in range(12)])
    many = {"runs": ",".join(map(str, [*runs, *more])), "episodes": "0"}  # 17: one too many
    r = client.get("/api/export/figures/trajectories.pdf", params=many)
    assert r.status_code == 409 and "at most 16 runs" in r.json()["detail"]
    assert client.get("/api/export/figures/betas.gif?runs=1").status_code == 422
    assert client.get("/api/export/figures/betas.pdf?runs=999").status_code == 404
    assert re.search("run 999", client.get("/api/export/tables/results.tex?runs=999").text)


def test_compare_two_groups_paired_on_episodes(client, store: Store):
    """CRFN vs concat on 3 seeds each over the same 4 test episodes, plus a 2-draw run."""
    from scipy import stats as sps

    rng = np.random.default_rng(0)
    spl = {"crfn": rng.uniform(0.5, 0.9, (3, 4)), "concat": rng.uniform(0.3, 0.7, (3, 4))}
    ids = {}
    for fusion in spl:
        configs = [preset_config("smoke", fusion=fusion, seed=s) for s in range(3)]
        ids[fusion] = store.create_runs(configs)
        for run, values in zip(ids[fusion], spl[fusion], strict=True):
            rows = [episode_row(str(k), v, split="test") for k, v in enumerate(values)]
            rows += [episode_row("extra", 1.0, split="test")] if fusion == "crfn" else []
            store.add_episodes(run, rows)
    a, b = (",".join(map(str, ids[f])) for f in ("crfn", "concat"))
    r = client.get("/api/compare", params={"a": a, "b": b, "metric": "spl", "margin": 2})
    assert r.status_code == 200, r.text
    body = r.json()
    means_a, means_b = 100 * spl["crfn"].mean(axis=1), 100 * spl["concat"].mean(axis=1)
    welch = sps.ttest_ind(means_a, means_b, equal_var=False)
    assert body["episodes"] == 4  # "extra" is not shared: left out
    assert body["difference"]["mean"] == pytest.approx(means_a.mean() - means_b.mean())
    assert body["difference"]["low"] == pytest.approx(welch.confidence_interval().low)
    assert body["p"] == pytest.approx(welch.pvalue) and body["difference"]["over"] == "seeds"
    assert (body["n_a"], body["n_b"], body["split"]) == (3, 3, "test")
    assert body["a"]["label"] == "CRFN (β=0.2)" and body["b"]["label"] == "AV-Nav (concat)"
    assert [p["seed"] for p in body["pairs"]] == [0, 1, 2]
    assert body["sentence"].startswith("CRFN (β=0.2) \u2212 AV-Nav (concat), test SPL: ")
    assert "over 3 seeds" in body["sentence"] and "within ±2" in body["sentence"]
    assert 0 <= body["probability_of_improvement"]["mean"] <= 1
    # What 3 seeds a side could find: the pooled SD and the difference at 80 % power.
    sens = body["sensitivity"]
    sd = np.sqrt((means_a.var(ddof=1) + means_b.var(ddof=1)) / 2)
    assert sens["seed_sd"] == pytest.approx(sd) and (sens["power"], sens["alpha"]) == (0.8, 0.05)
    assert stats.welch_power(sens["detectable"], sd, 3, 3) == pytest.approx(0.8)
    # Errors name what is wrong.
    bad = client.get("/api/compare", params={"a": a, "b": a})
    assert bad.status_code == 409 and "in both a and b" in bad.json()["detail"]
    val = client.get("/api/compare", params={"a": a, "b": b, "split": "val"})
    assert val.status_code == 409 and "have no val evaluation" in val.json()["detail"]
    assert client.get("/api/compare", params={"a": a, "b": b, "metric": "x"}).status_code == 422
    assert client.get("/api/compare", params={"a": a, "b": b, "margin": 0}).status_code == 422


def test_degenerate_comparisons_and_curves_answer_with_nulls_not_a_server_error(client, store):
    """One shared episode per run leaves the same-seed pairs with no test, and runs whose step
    ranges do not meet leave grid steps with no value: JSON has no NaN, so these are null (they
    were a 500 before)."""
    crfn = store.create_runs([preset_config("smoke", seed=s) for s in range(2)])
    concat = store.create_runs([preset_config("smoke", fusion="concat", seed=s) for s in range(2)])
    for i, run in enumerate((*crfn, *concat)):
        store.add_episodes(run, [episode_row("0", 0.25 * (i + 1), split="val")])
    a, b = ",".join(map(str, crfn)), ",".join(map(str, concat))
    r = client.get("/api/compare", params={"a": a, "b": b, "split": "val"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert [p["p"] for p in body["pairs"]] == [None, None] and body["p"] is not None
    one = client.get("/api/compare", params={"a": crfn[0], "b": concat[0], "split": "val"}).json()
    assert one["p"] is None and "no test: one episode" in one["sentence"]
    assert one["sensitivity"]["seed_sd"] is None and one["sensitivity"]["detectable"] is None
    store.add_points(crfn[0], [(u, 16 * u, "train/spl", 0.1 * u) for u in range(1, 5)])
    store.add_points(crfn[1], [(u, 16 * u, "train/spl", 0.1) for u in range(20, 25)])
    params = {"runs": a, "key": "train/spl", "grid": "interpolated"}
    curves = client.get("/api/aggregate/curves", params=params)
    assert curves.status_code == 200, curves.text
    (group,) = curves.json()["groups"]
    gap = [m for m, n in zip(group["mean"], group["n"], strict=True) if n == 0]
    assert gap and all(m is None for m in gap)
    # At the measured steps (the default) there is no gap: each step is some run's.
    measured = client.get("/api/aggregate/curves", params={**params, "grid": "measured"}).json()
    (group,) = measured["groups"]
    assert measured["grid"] == "measured" and "series" not in group
    assert group["x"] == [1, 2, 3, 4, 20, 21, 22, 23, 24] and group["n"] == [1] * 9
    assert group["mean"] == pytest.approx([0.1, 0.2, 0.3, 0.4] + [0.1] * 5)


def test_groups_of_one_method_are_told_apart_by_what_differs(store: Store):
    from backend.aggregate import groups

    ids = store.create_runs(
        [preset_config("smoke", num_updates=n, seed=s) for n in (6, 30, 60) for s in (0, 1)]
    )
    labels = [g.label for g in groups([store.get_run(i) for i in ids])]
    assert labels == [f"CRFN (β=0.2) (num_updates={n})" for n in (6, 30, 60)]


def test_the_compare_page_s_run_labels_are_the_server_s_groups(client, store: Store):
    """Seeds of one config share a label (speed-only and evaluation-only fields do not split
    them), other configs are told apart by what differs, a lone run is just its method."""
    crfn = store.create_runs([preset_config("smoke", seed=0), preset_config("smoke", seed=1,
                              torch_threads=4, test_draws=3, probe="mean")])  # fmt: skip
    concat = store.create_runs([preset_config("smoke", fusion="concat", seed=0)])
    other_lr = store.create_runs([preset_config("smoke", lr=1e-3, seed=0)])
    ids = ",".join(map(str, [*crfn, *concat, *other_lr]))
    labels = client.get("/api/runs/batch", params={"ids": ids}).json()["labels"]
    a, b = crfn
    assert labels == {
        str(a): f"CRFN (β=0.2) (lr=0.00025) · seed 0 · #{a}",
        str(b): f"CRFN (β=0.2) (lr=0.00025) · seed 1 · #{b}",
        str(concat[0]): f"AV-Nav (concat) · seed 0 · #{concat[0]}",
        str(other_lr[0]): f"CRFN (β=0.2) (lr=0.001) · seed 0 · #{other_lr[0]}",
    }
    lone = client.get("/api/runs/batch", params={"ids": concat[0]}).json()["labels"]
    assert lone == {str(concat[0]): "AV-Nav (concat)"}


def test_compare_refuses_runs_of_different_datasets_or_simulators(client, store: Store):
    tiny = store.create_runs([preset_config("smoke", seed=s) for s in range(2)])
    other = store.create_runs([preset_config("smoke", dataset="replica-like", fusion="concat")])
    for run in (*tiny, *other):
        store.add_episodes(run, [episode_row("0", 0.5, split="test")])
    r = client.get("/api/compare", params={"a": f"{tiny[0]},{tiny[1]}", "b": str(other[0])})
    assert r.status_code == 409 and "dataset" in r.json()["detail"]


def test_a_checkpoint_saved_twice_is_one_row(store: Store):
    (run,) = store.create_runs([preset_config("smoke")])
    store.add_checkpoint(run, 4, 64, "/x/ckpt_000004.pt", {})  # the stop during its evaluation
    store.add_checkpoint(run, 4, 64, "/x/ckpt_000004.pt", {"val/spl": 0.5})  # after the resume
    with store.read() as s:
        from backend.models import Checkpoint

        rows = s.query(Checkpoint).filter_by(run_id=run).all()
    assert [(c.update, c.metrics) for c in rows] == [(4, {"val/spl": 0.5})]


def _pdflatex(tmp_path, table_tex: str) -> subprocess.CompletedProcess:
    doc = (
        "\\documentclass{article}\n\\usepackage{booktabs}\n\\begin{document}\n"
        f"{table_tex}\nTable~\\ref{{tab:results}}.\n\\end{{document}}\n"
    )
    (tmp_path / "t.tex").write_text(doc)
    return subprocess.run(
        [_tool("pdflatex"), "-interaction=nonstopmode", "-halt-on-error", "t.tex"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def _tool(name: str) -> str:
    found = shutil.which(name)
    if not found:
        pytest.fail(f"{name} is not installed: run scripts/ensure-test-services.sh as root")
    return found


def test_latex_tables_compile_with_pdflatex(client, runs, tmp_path):
    tex = client.get("/api/export/tables/results.tex", params={"runs": ",".join(map(str, runs))})
    done = _pdflatex(tmp_path, tex.text)
    assert done.returncode == 0, done.stdout[-2000:]
    assert (tmp_path / "t.pdf").stat().st_size > 1000
    # Every special character in a label or caption, escaped (not one of them stops pdflatex)
    cell = {"spl": 50.0, "spl_ci95": 1.0, "success": 60.0, "success_ci95": 1.0, "sna": 40.0,
            "sna_ci95": 1.0, "n": 1, "episodes": [10], "draws": [1]}  # fmt: skip
    table = {
        "protocol": "test_split & 100% {odd} #1 ~x^2 \\path $5",
        "interval": "95 % Student-t over seeds",
        "rows": [
            {"label": "CRFN (β=0.2) 50% & lr_x #1 {a} ~ ^ \\ $ − ± · é", "cells": {"heard": cell}}
        ],
    }
    text = export.table_latex(table, caption="A_b & 5% #1")
    done = _pdflatex(tmp_path, text)
    assert done.returncode == 0, done.stdout[-2000:]
    words = subprocess.run(
        [_tool("pdftotext"), str(tmp_path / "t.pdf"), "-"], capture_output=True, text=True
    ).stdout  # the label reads as written (OT1's underscore is a rule pdftotext skips)
    assert "50% & lr" in words and "#1 {a}" in words and "100% {odd}" in words


def test_a_figure_drawn_again_from_the_same_runs_is_the_same_file(client, runs):
    ids = ",".join(map(str, runs))
    for fmt in ("pdf", "svg", "png"):
        first, again = (
            client.get(f"/api/export/figures/betas.{fmt}", params={"runs": ids}).content
            for _ in range(2)
        )
        assert first == again, f"betas.{fmt} differs between two exports of the same runs"


def test_pdf_figures_embed_no_type3_fonts(client, runs, tmp_path):
    ids = ",".join(map(str, runs))
    for name in ("betas", "curves"):
        pdf = client.get(f"/api/export/figures/{name}.pdf", params={"runs": ids})
        (tmp_path / f"{name}.pdf").write_bytes(pdf.content)
        fonts = subprocess.run(
            [_tool("pdffonts"), str(tmp_path / f"{name}.pdf")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.splitlines()[2:]
        assert fonts, f"{name}.pdf has no fonts: its text was drawn as paths"
        assert not [f for f in fonts if "Type 3" in f], fonts


def test_beta_colours_agree_between_dashboard_recording_and_exports():
    from pathlib import Path

    from trainer.tracking import SERIES_COLOURS

    charts = (Path(__file__).parents[1] / "frontend/src/charts.ts").read_text()
    for key, name in (("fusion/beta_v", "BETA_V_COLOR"), ("fusion/beta_a", "BETA_A_COLOR")):
        found = re.search(rf'{name} = "rgb\((\d+),\s*(\d+),\s*(\d+)\)"', charts)
        assert found and tuple(map(int, found.groups())) == SERIES_COLOURS[key], name
        assert export.BETA_COLOURS[key == "fusion/beta_a"] == tuple(
            c / 255 for c in SERIES_COLOURS[key]
        )


def test_figures_keep_the_legend_off_the_data_and_bands_to_several_seeds(client, runs, store):
    from backend.api.routers.runs import get_run

    chosen = [get_run(store, i) for i in runs]
    for figure in (
        export.beta_figure(store, chosen, "update", "std", "one"),
        export.curves_figure(store, chosen, ["val/spl"], "update", "std", "two"),
    ):
        fig = figure.fig
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (legend,) = fig.legends
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer))
        figure.render("png")  # closes it
    # One run: no band, so no caption saying what a band means; no note in the figure.
    one = export.curves_figure(store, chosen[:1], ["val/spl"], "update", "std", "one")
    assert one.fig.get_suptitle() == "" and not one.fig.axes[0].collections
    assert "shaded" not in one.caption and one.caption.startswith("val SPL against PPO update")
    assert one.fig.axes[0].get_ylabel() == "val SPL (%)"  # SPL in % as the tables show it
    one.render("png")
    where = export.curves_figure(store, chosen[:1], ["val/spl"], "update", "std", "one", where="x")
    assert where.fig.axes[0].get_title() == "x" and ", x;" in where.caption  # e.g. "unheard"
    where.render("png")
    two = export.curves_figure(store, chosen[:2], ["val/spl"], "update", "std", "one", 0.5)
    assert two.fig.get_suptitle() == "" and two.fig.axes[0].collections
    assert "shaded: mean ± 1 standard deviation" in two.caption
    assert "EMA smoothing 0.50" in two.caption and "SPL, SR and SNA in %" in two.caption
    two.render("png")
    caption = client.get(
        "/api/export/figures/curves.caption.txt",
        params={"runs": f"{runs[0]},{runs[1]}", "smooth": 0.5, "width": "one"},
    )
    assert caption.status_code == 200 and caption.headers["content-type"].startswith("text/plain")
    assert caption.text == two.caption + "\n"
    bad = client.get("/api/export/figures/nothing.caption.txt", params={"runs": runs[0]})
    assert bad.status_code == 422
    betas = client.get("/api/export/figures/betas.caption.txt", params={"runs": runs[2]})
    assert betas.status_code == 409  # no CRFN run: as its figure


def test_a_curves_export_draws_the_compare_view_it_came_from(client, runs, store):
    """WYSIWYG: one curve per run (labelled as on the page) or seed groups, and the x range,
    y range and log scale of the chart."""
    from backend.api.routers.runs import get_run

    ids = ",".join(map(str, runs[:4]))
    base = {"runs": ids, "keys": "val/spl"}
    per_run = client.get("/api/export/figures/curves.csv", params={**base, "mode": "runs"})
    grouped = client.get("/api/export/figures/curves.csv", params=base)
    assert per_run.status_code == grouped.status_code == 200

    def drawn(r):
        return {
            (row["group"], row["run"], row["kind"]) for row in csv.DictReader(io.StringIO(r.text))
        }

    # Runs: each run's measured points, by the paper's name of its method; groups: those and
    # the mean at each step.
    per_method = {"CRFN": runs[:2], "AV-Nav": runs[2:4]}
    assert drawn(per_run) == {(m, str(r), "run") for m, ids in per_method.items() for r in ids}
    assert drawn(grouped) == drawn(per_run) | {(m, "", "mean") for m in per_method}
    chosen = [get_run(store, i) for i in runs[:4]]
    view = export.PlotView(per_run=True, x_range=(2, 8), y_range=(0.01, 1.0), y_log=True)
    figure = export.curves_figure(store, chosen, ["val/spl"], "update", "std", "one", 0, view)
    ax = figure.fig.axes[0]
    assert ax.get_xlim() == (2, 8) and ax.get_yscale() == "log"
    assert len(ax.lines) == 4 and not ax.collections  # runs: no seed band
    # The page's y range is in its units (SPL 0-1): drawn in percent.
    assert ax.get_ylim() == (1.0, 100.0) and ax.get_ylabel() == "val SPL (%)"
    figure.render("png")
    r = client.get("/api/export/figures/curves.pdf", params={**base, "y_log": True, "x_min": 3})
    assert r.status_code == 200 and r.content.startswith(b"%PDF")
    bad = client.get("/api/export/figures/curves.png", params={**base, "mode": "seeds"})
    assert bad.status_code == 422


def test_a_runs_evaluations_per_checkpoint_with_intervals_over_episodes(client, store: Store):
    from scipy import stats as sps

    (run,) = store.create_runs([preset_config("smoke")])
    spl = {2: [[0.2, 0.4, 0.9], [0.4, 0.4, 0.7]], 4: [[0.5, 0.7, 0.8], [0.5, 0.9, 0.6]]}
    rows = [
        episode_row(str(k), v, checkpoint=update, draw=d)
        for update, by_draw in spl.items()
        for d, values in enumerate(by_draw)
        for k, v in enumerate(values)
    ]
    rows.append(episode_row("0", 0.0, checkpoint=4, blank="audio"))  # a probe: left out
    rows.append(episode_row("0", 1.0, checkpoint=4, split="test"))  # another split
    store.add_episodes(run, rows)
    r = client.get(f"/api/runs/{run}/evaluations")
    assert r.status_code == 200, r.text
    body = r.json()
    assert [e["update"] for e in body] == [2, 4]
    for e in body:
        per_episode = 100 * np.mean(spl[e["update"]], axis=0)  # draws averaged
        low, high = sps.t.interval(0.95, 2, loc=per_episode.mean(), scale=sps.sem(per_episode))
        assert (e["episodes"], e["draws"]) == (3, 2)
        assert e["spl"] == pytest.approx(per_episode.mean())
        # A proportion's interval stays within [0, 100] %: clipped where Student-t leaves it.
        assert (e["spl_low"], e["spl_high"]) == (
            pytest.approx(max(0.0, low)), pytest.approx(min(100.0, high)))  # fmt: skip
        assert e["success"] == pytest.approx(100.0)  # every spl > 0 succeeded
        assert e["success_high"] == 100.0  # no spread: the interval is the point
    assert body[0]["spl_low"] == 0.0  # 50 ± 66: t reaches -16 % for checkpoint 2
    assert client.get(f"/api/runs/{run}/evaluations?split=test").json()[0]["spl"] == 100.0
    assert client.get("/api/runs/999/evaluations").status_code == 404
    assert client.get(f"/api/runs/{run}/evaluations?split=train").status_code == 422


def test_a_server_start_scores_the_finished_runs_before_the_first_compare(
    client, runs, monkeypatch
):
    """aggregate.warm (run by `avnav serve` as it starts) scores the newest finished runs on
    test and both probes: the first Table 1 then computes no run result of its own."""
    from sqlalchemy import update

    from backend import aggregate
    from backend.models import Run

    store = client.app.state.store
    finished = runs[:4]
    with store.write() as s:
        s.execute(update(Run).where(Run.id.in_(finished)).values(status="finished"))
    for kept in (aggregate._RESULTS, aggregate._TABLES):
        kept.clear()
    assert aggregate.warm(store) == 3 * len(finished)  # the queued run is left
    scored = []
    real = aggregate._run_result
    monkeypatch.setattr(
        aggregate, "_run_result", lambda *a, **k: scored.append(a[1].id) or real(*a, **k)
    )
    ids = ",".join(map(str, finished))
    for blank in (None, "audio", "visual"):
        params = {"runs": ids, **({"blank": blank} if blank else {})}
        assert client.get("/api/aggregate/table", params=params).status_code == 200
    assert scored == []
    # A run that was not warmed is scored by the request, once.
    with store.write() as s:
        s.execute(update(Run).where(Run.id == runs[4]).values(status="finished"))
    assert client.get("/api/aggregate/table", params={"runs": str(runs[4])}).status_code == 200
    assert scored == [runs[4]]
