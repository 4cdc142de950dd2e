"""The paired verdict exported as a paper cites it: the forest plot (PDF/SVG/PNG and its CSV)
and the LaTeX table carry the numbers of GET /api/compare, and the table compiles."""

import csv
import io

import pytest
from test_results import _pdflatex

OWNER = {"owner": "test:1"}


def method(client, name: str, shift: float) -> str:
    """Three seeds of a method trained elsewhere, 12 shared test episodes each."""
    ids = []
    for seed in range(3):
        key = f"{name}-{seed}"
        body = {"key": key, "name": key, **OWNER, "config": {"method": name, "seed": seed}}
        r = client.post("/api/client/runs", json=body)
        run = r.json()["id"]
        noise = [0.01 * ((e * 7 + len(name)) % 3) for e in range(12)]  # no constant pairs
        spl = [min(1.0, 0.3 + shift + 0.02 * seed + 0.03 * (e % 5) + noise[e]) for e in range(12)]
        episodes = [{"episode_id": str(e), "spl": s, "success": 1} for e, s in enumerate(spl)]
        client.post(f"/api/runs/{run}/log", json={**OWNER, "episodes": episodes})
        ids.append(str(run))
    return ",".join(ids)


@pytest.fixture
def pair(client):
    return {"a": method(client, "CRFN", 0.1), "b": method(client, "AV-Nav", 0.0)}


def test_the_forest_plot_export_draws_the_comparison(client, pair):
    c = client.get("/api/compare", params=pair).json()
    rows = list(csv.DictReader(io.StringIO(client.get("/api/export/figures/paired.csv",
                                                      params=pair).text)))  # fmt: skip
    assert [r["row"] for r in rows] == ["pair"] * 3 + ["A - B"]
    for row, p in zip(rows, sorted(c["pairs"], key=lambda p: p["seed"]), strict=False):
        assert int(row["seed"]) == p["seed"]
        assert float(row["mean"]) == pytest.approx(p["difference"]["mean"])
    last = rows[-1]
    assert (float(last["low"]), float(last["high"])) == (
        pytest.approx(c["difference"]["low"]), pytest.approx(c["difference"]["high"]))  # fmt: skip
    for fmt, magic in (("png", b"\x89PNG"), ("pdf", b"%PDF"), ("svg", b"<?xml")):
        r = client.get(f"/api/export/figures/paired.{fmt}", params={**pair, "width": "two"})
        assert r.status_code == 200 and r.content.startswith(magic), fmt
    r = client.get("/api/export/figures/paired.png", params={"a": pair["a"], "b": pair["a"]})
    assert r.status_code == 409 and "in both a and b" in r.json()["detail"]


def test_the_paired_table_is_the_comparison_in_latex_and_compiles(client, pair, tmp_path):
    c = client.get("/api/compare", params={**pair, "margin": 3}).json()
    tex = client.get("/api/export/tables/paired.tex", params={**pair, "margin": 3}).text
    d = c["difference"]
    assert f"{d['mean']:+.1f} [{d['low']:.1f}, {d['high']:.1f}]".replace("-", "$-$") in tex
    assert "unadjusted, one claim" in tex and "20 relabellings" in tex
    assert f"Welch $p$ & {c['p']:.2g}" in tex and "TOST $p$ ($\\pm$3)" in tex
    assert "CRFN $-$ AV-Nav" in tex  # the sentence, escaped, as the caption
    done = _pdflatex(tmp_path, tex.replace("tab:paired", "tab:results"))
    assert done.returncode == 0, done.stdout[-2000:]
    assert "Overfull" not in done.stdout
