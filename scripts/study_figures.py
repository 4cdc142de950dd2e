"""Write a study's figures and tables with the platform's own export (the functions behind
``GET /api/export/...``): what docs/STUDY.md lists under "Figures and tables".

    python scripts/study_figures.py --tag study:crfn-quick-v1 --out results/crfn-quick-v1/figures

From the study's finished runs (in the database of AVNAV_DATABASE_URL, or bundles imported
into one), into ``--out``:
- ``betas``: beta_v / beta_a over training of the CRFN runs (mean and 95 % band over seeds);
- ``val-spl-unheard`` / ``val-spl-heard``: val SPL against frames per fusion (mean and 95 %
  band over seeds), one figure per sound set (the two tasks' curves are not comparable);
- ``trajectories``: CRFN against AV-Nav (concat) on the same test episodes, one seed's runs
  side by side, SPL in each title;
- ``results.tex`` / ``probe-audio.tex`` / ``probe-visual.tex``: the Table 1-style table and the
  modality probes (test, best val checkpoint, draws averaged, 95 % intervals).
Figures as PDF and PNG (``--formats``), each with the CSV of what it draws and its caption
(``NAME.caption.txt``: bands, smoothing, units); the betas the page wide (a panel per sound
set), the rest a column wide. Run it again as runs finish: every file is rewritten.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

EPISODES = 4  # rows of the trajectory grid


def study_runs(store, tag: str) -> list:
    """The tag's finished, unarchived runs, by sounds, fusion and seed."""
    runs = [r for r in store.list_runs("finished") if tag in (r.tags or []) and not r.archived_at]
    return sorted(runs, key=lambda r: (r.config["sounds"], r.config["fusion"], r.seed))


def side_by_side(runs: list) -> list:
    """CRFN and concat runs of one seed on unheard sounds (the lowest seed both have), or []."""
    by = {(r.config["fusion"], r.seed): r for r in runs if r.config["sounds"] == "unheard"}
    seeds = sorted(s for f, s in by if f == "crfn" and ("concat", s) in by)
    return [by["concat", seeds[0]], by["crfn", seeds[0]]] if seeds else []


def shared_episodes(store, runs: list, count: int) -> list[str]:
    """The first ``count`` test episode ids (in the split's order) every one of ``runs`` has."""
    from sqlalchemy import select

    from backend.models import Episode

    with store.read() as s:
        sets = [
            set(
                s.scalars(
                    select(Episode.episode_id).where(
                        Episode.run_id == r.id,
                        Episode.kind == "eval",
                        Episode.split == "test",
                        Episode.blank.is_(None),
                    )  # fmt: skip
                )
            )
            for r in runs
        ]
    common = set.intersection(*sets) if sets else set()
    return sorted(common, key=lambda e: (len(e), e))[:count]


def write_figures(store, runs: list, out: Path, formats: list[str]) -> list[Path]:
    from backend import aggregate, export
    from backend.paper import paper_labels

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(name: str, figure) -> None:
        for fmt in ["csv", "caption", *formats]:  # the figure last: rendering closes it
            path = out / (f"{name}.caption.txt" if fmt == "caption" else f"{name}.{fmt}")
            path.write_bytes(figure.render(fmt))
            written.append(path)

    if any(export.learns_betas(r.config) for r in runs):
        save("betas", export.beta_figure(store, runs, "env_steps", "ci95", "page"))
    for sounds in sorted({r.config["sounds"] for r in runs}, reverse=True):  # unheard first
        mine = [r for r in runs if r.config["sounds"] == sounds]
        figure = export.curves_figure(
            store, mine, ["val/spl"], "env_steps", "ci95", "column", where=f"{sounds} sounds"
        )
        save(f"val-spl-{sounds}", figure)
    pair = side_by_side(runs)
    episodes = shared_episodes(store, pair, EPISODES) if pair else []
    if episodes:
        grid = export.trajectory_grid(store, pair, episodes, "test", "unheard", "column")
        save("trajectories", grid)
    for name, blank, caption in (
        ("results", None, ""),
        ("probe-audio", "audio", "Modality probe: audio input blanked (shuffle)"),
        ("probe-visual", "visual", "Modality probe: visual input blanked (shuffle)"),
    ):
        table = aggregate.results_table(store, runs, "test", blank)
        path = out / f"{name}.tex"
        names = paper_labels(runs, ignore=("sounds",))
        path.write_text(export.table_latex(table, caption, label=f"tab:{name}", names=names))
        written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tag", required=True, help="the study's tag, e.g. study:crfn-quick-v1")
    parser.add_argument("--out", required=True, help="folder for the figures and tables")
    parser.add_argument("--formats", default="pdf,png", help="figure formats (pdf, svg, png)")
    args = parser.parse_args()
    from backend import export
    from backend.settings import load_settings
    from backend.store import Store

    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    unknown = [f for f in formats if f not in export.FORMATS]
    if unknown:
        parser.error(f"--formats: {', '.join(unknown)} not one of {', '.join(export.FORMATS)}")
    store = Store(load_settings().database_url)
    runs = study_runs(store, args.tag)
    if not runs:
        sys.exit(f"no finished run is tagged {args.tag!r} in {store.url}")
    written = write_figures(store, runs, Path(args.out), formats)
    print(f"{len(runs)} runs -> {len(written)} files in {args.out}")


if __name__ == "__main__":
    main()
