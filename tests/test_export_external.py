"""Table exports of runs trained elsewhere: a metric they did not measure (SNA) is a null in
the results table, and every export writes it as missing instead of failing (the LaTeX export
was a 500: round(None))."""

import csv
import io

from backend import export


def table() -> dict:
    def cell(spl: float, sna: float | None) -> dict:
        return {"spl": spl, "spl_ci95": 2.0, "success": 80.0, "success_ci95": 3.0, "sna": sna,
                "sna_ci95": None if sna is None else 1.0, "n": 3, "over": "seeds",
                "episodes": [24], "draws": [1]}  # fmt: skip

    return {
        "protocol": "test episodes of each run's best val checkpoint",
        "interval": "95 % Student-t over seeds",
        "rows": [
            {"label": "av-nav", "runs": [1, 2, 3], "cells": {"heard": cell(45.0, None)}},
            {"label": "crfn", "runs": [4, 5, 6], "cells": {"heard": cell(55.0, None)}},
            {"label": "ours", "runs": [7], "cells": {"heard": cell(50.0, 30.0)}},
        ],
    }


def test_latex_writes_an_unmeasured_metric_as_missing_and_bolds_the_measured_best():
    rows = [line for line in export.table_latex(table()).splitlines() if "$\\pm$" in line]
    av_nav, crfn, ours = (r.removesuffix(" \\\\").split(" & ") for r in rows)
    assert len(ours) == 4  # heard only: no empty unheard columns
    assert av_nav[3] == "--" and crfn[3] == "--"  # heard SNA
    assert crfn[1].startswith("\\textbf{55.0}") and not av_nav[1].startswith("\\textbf")
    assert ours[3].startswith("\\textbf{30.0}")  # the only SNA measured is the best


def test_csv_leaves_it_empty():
    rows = list(csv.DictReader(io.StringIO(export.table_csv(table()).decode())))
    assert [r["heard_sna"] for r in rows] == ["", "", "30.0"]
    assert rows[0]["heard_spl"] == "45.0"
