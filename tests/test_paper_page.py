"""The exports in a paper: a two-column LaTeX page (``\\documentclass[twocolumn]{article}``,
a 7 in text of two 3.3 in columns) with every exported figure (PDF, at its natural size: a
column figure in a column, a page figure across both) and table (Table 1, a probe, the paired
verdict, and a Table 1 of long names and wide numbers) compiles with pdflatex, and no box is
overfull by more than 1 pt. The page goes to test-artifacts/paper-page.pdf (and .png)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from test_results import _tool, runs  # noqa: F401 (the fixture of five runs)

from backend import export

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
# Letter paper with a 7 in text: columns of (7 - 0.33) / 2 = 3.335 in.
PREAMBLE = r"""\documentclass[twocolumn]{article}
\usepackage{booktabs,graphicx}
\setlength{\textwidth}{7in}\setlength{\columnsep}{0.33in}
\setlength{\oddsidemargin}{-0.25in}\setlength{\evensidemargin}{-0.25in}
\setlength{\textheight}{9in}\setlength{\topmargin}{-0.5in}
\begin{document}
"""
OVERFULL = re.compile(r"Overfull \\[hv]box \(([\d.]+)pt too (?:wide|high)\)")


def overfull(log: str) -> list[float]:
    """How far each overfull box of a pdflatex log reaches past its room, in pt."""
    return [float(m) for m in OVERFULL.findall(log)]


def test_the_overfull_box_check_reads_pdflatex_s_log():
    log = (
        "Overfull \\hbox (158.2pt too wide) in paragraph at lines 5--9\n"
        "Overfull \\vbox (0.5pt too high) has occurred while \\output is active"
    )
    assert overfull(log) == [158.2, 0.5] and overfull("no warnings") == []


def _figure(name: str, caption: str, page: bool) -> str:
    env = "figure*" if page else "figure"
    return (
        f"\\begin{{{env}}}[t]\\centering\\includegraphics{{{name}}}"
        f"\\caption{{{export.latex_escape(caption)}}}\\end{{{env}}}\n"
    )


def _wide_table() -> str:
    """Table 1 as wide as it gets: long method names, three-digit means, both sound sets."""
    cell = {"spl": 100.0, "spl_ci95": 10.2, "success": 100.0, "success_ci95": 18.0, "sna": 99.9,
            "sna_ci95": 10.3, "n": 1, "episodes": [1000], "draws": [3]}  # fmt: skip
    rows = [
        {"label": name, "runs": [i], "cells": {"heard": cell, "unheard": cell}}
        for i, name in enumerate(("concat with CRFN's parameters", "CRFN, β fixed at 0.5"))
    ]
    table = {"protocol": "test episodes", "interval": "95 % Student-t over seeds", "rows": rows}
    return export.table_latex(table, label="tab:wide")


def test_a_two_column_page_of_every_export_compiles_without_overfull_boxes(
    client,
    runs,  # noqa: F811
    tmp_path,
):
    ids = ",".join(map(str, runs))
    body = [PREAMBLE]
    figures = [
        ("curves", {"keys": "val/spl", "band": "ci95", "smooth": 0.5}),
        ("betas", {}),
        ("trajectories", {"runs": f"{runs[0]},{runs[2]}", "episodes": "0,1"}),
    ]
    for name, params in figures:
        for width in ("column", "page"):
            query = {"runs": ids, "width": width, **params}
            pdf = client.get(f"/api/export/figures/{name}.pdf", params=query)
            assert pdf.status_code == 200, pdf.text
            (tmp_path / f"{name}-{width}.pdf").write_bytes(pdf.content)
            caption = client.get(f"/api/export/figures/{name}.caption.txt", params=query)
            assert caption.status_code == 200, caption.text
            body.append(_figure(f"{name}-{width}.pdf", caption.text.strip(), width == "page"))
    pair = {"a": f"{runs[0]},{runs[1]}", "b": f"{runs[2]},{runs[3]}", "split": "val"}
    forest = client.get("/api/export/figures/paired.pdf", params=pair)
    assert forest.status_code == 200, forest.text
    (tmp_path / "paired.pdf").write_bytes(forest.content)
    caption = client.get("/api/export/figures/paired.caption.txt", params=pair)
    assert caption.status_code == 200 and "equivalence margin ±2" in caption.text, caption.text
    body.append(_figure("paired.pdf", caption.text.strip(), False))
    for name in ("results", "probe-audio"):
        tex = client.get(f"/api/export/tables/{name}.tex", params={"runs": ids})
        assert tex.status_code == 200, tex.text
        body.append(tex.text)
    body.append(client.get("/api/export/tables/paired.tex", params=pair).text)
    body.append(_wide_table())
    body.append("Tables~\\ref{tab:results}, \\ref{tab:paired} and \\ref{tab:wide}.\n")
    body.append("\\end{document}\n")
    (tmp_path / "page.tex").write_text("".join(body))
    done = subprocess.run(
        [_tool("pdflatex"), "-interaction=nonstopmode", "-halt-on-error", "page.tex"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:]
    log = (tmp_path / "page.log").read_text(errors="replace")
    assert "LaTeX Warning: Float too large" not in log
    too_wide = [pt for pt in overfull(log) if pt > 1.0]
    assert not too_wide, [line for line in log.splitlines() if "Overfull" in line]
    ARTIFACTS.mkdir(exist_ok=True)
    shutil.copy(tmp_path / "page.pdf", ARTIFACTS / "paper-page.pdf")
    if shutil.which("pdftoppm"):  # to look at (poppler-utils: scripts/ensure-test-services.sh)
        subprocess.run(
            ["pdftoppm", "-png", "-r", "110", str(ARTIFACTS / "paper-page.pdf"),
             str(ARTIFACTS / "paper-page")], check=True, timeout=120,
        )  # fmt: skip


@pytest.mark.parametrize("width", ["column", "page"])
def test_figures_are_exactly_their_width(client, runs, width, tmp_path):  # noqa: F811
    """No tight bounding box: a figure is the width asked, so it is set at its natural size."""
    pdf = client.get(
        "/api/export/figures/curves.pdf", params={"runs": ",".join(map(str, runs)), "width": width}
    )
    (tmp_path / "f.pdf").write_bytes(pdf.content)
    info = subprocess.run(
        [_tool("pdfinfo"), str(tmp_path / "f.pdf")], capture_output=True, text=True, check=True
    ).stdout
    size = re.search(r"Page size:\s+([\d.]+) x ([\d.]+) pts", info)
    assert size and float(size[1]) == pytest.approx({"column": 3.3, "page": 7.0}[width] * 72)
