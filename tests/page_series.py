"""The Compare page's smoothing computed by the page's own code: frontend/src/series.ts
compiled with the frontend's TypeScript compiler and run by node, so that a test compares an
export's CSV with what the page draws from the same API answers (not with a Python copy)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

FRONTEND = Path(__file__).resolve().parents[1] / "frontend"
RUNNER = """import { ema } from "./series.js";
let input = "";
process.stdin.on("data", (d) => (input += d));
process.stdin.on("end", () => {
  const cases = JSON.parse(input);
  process.stdout.write(JSON.stringify(cases.map((c) => ema(c.values, c.weight, c.x))));
});
"""


def compile_series(out: Path) -> Path:
    """series.ts as an ES module in ``out`` (its imports are types only: none is left)."""
    tsc = FRONTEND / "node_modules" / ".bin" / "tsc"
    if not tsc.exists() or not shutil.which("node"):
        pytest.fail("node and the frontend's packages are needed: make frontend")
    subprocess.run(
        [str(tsc), "--ignoreConfig", "src/series.ts", "--outDir", str(out), "--module", "esnext",
         "--target", "es2022", "--skipLibCheck"],
        cwd=FRONTEND, check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    (out / "package.json").write_text('{"type": "module"}')
    (out / "run.js").write_text(RUNNER)
    return out


def page_ema(folder: Path, cases: list[dict]) -> list[list[float | None]]:
    """series.ts ``ema(values, weight, x)`` of each case, as the page computes it."""
    done = subprocess.run(
        [shutil.which("node") or "node", str(folder / "run.js")],
        input=json.dumps(cases), capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    return json.loads(done.stdout)


def export_rows(client, params: dict) -> list[dict]:
    import csv
    import io

    r = client.get("/api/export/figures/curves.csv", params=params)
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def assert_export_is_the_page(client, folder: Path, runs: list[int], key: str, axis: str,
                              weight: float) -> int:  # fmt: skip
    """The curves CSV of both modes against what the Compare page draws from its own requests
    (``api.metrics`` per run, ``api.curves`` for groups) smoothed by series.ts; how many
    numbers were compared."""
    ids = ",".join(map(str, runs))
    base = {"runs": ids, "keys": key, "axis": axis, "smooth": weight}
    compared = 0
    # One curve per run: the page's GET /api/runs/{id}/metrics (max_points as api.ts sends).
    rows = export_rows(client, {**base, "mode": "runs"})
    for run in runs:
        m = client.get(f"/api/runs/{run}/metrics",
                       params={"keys": key, "axis": axis, "max_points": 2000}).json()  # fmt: skip
        (s,) = m["series"]
        assert not s["downsampled"]  # every measured point, as the export smooths them
        (page,) = page_ema(folder, [{"values": s["y"], "weight": weight, "x": s["x"]}])
        mine = [r for r in rows if r["run"] == str(run) and r["kind"] == "run"]
        assert [float(r["step"]) for r in mine] == s["x"]
        assert [float(r["value"]) for r in mine] == pytest.approx(s["y"], rel=1e-12)
        assert [float(r["smoothed"]) for r in mine] == pytest.approx(page, rel=1e-9)
        compared += len(page)
    # Seed groups: the page's GET /api/aggregate/curves, mean and band edges smoothed by x.
    rows = export_rows(client, {**base, "mode": "groups", "band": "ci95"})
    curves = client.get("/api/aggregate/curves", params={"runs": ids, "key": key, "axis": axis,
                                                         "band": "ci95"}).json()  # fmt: skip
    assert curves["grid"] == "measured"
    for g in curves["groups"]:
        cases = [{"values": g[k], "weight": weight, "x": g["x"]} for k in ("mean", "lower",
                                                                            "upper")]  # fmt: skip
        mean, lower, upper = page_ema(folder, cases)
        # The export names the group by the paper's name in its sound condition's panel; its
        # run rows say which runs it is.
        found = {(r["group"], r["sounds"]) for r in rows if r["run"] and int(r["run"]) in g["runs"]}
        (where,) = found
        group = [r for r in rows if (r["group"], r["sounds"]) == where]
        assert {int(r["run"]) for r in group if r["run"]} == set(g["runs"])
        mine = [r for r in group if r["kind"] == "mean"]
        assert [float(r["step"]) for r in mine] == g["x"]
        assert [int(r["n"]) for r in mine] == g["n"]
        assert [float(r["value"]) for r in mine] == pytest.approx(g["mean"], rel=1e-12)
        for column, page in (("smoothed", mean), ("smoothed_lower", lower),
                             ("smoothed_upper", upper)):  # fmt: skip
            assert [float(r[column]) for r in mine] == pytest.approx(page, rel=1e-9), column
        compared += len(mean)
    return compared
