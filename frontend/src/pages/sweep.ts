// The sweeps: a list (#/sweeps) and a page per sweep (#/sweeps/<id>?metric=...): the metric
// against each swept field (one point per seed, the mean with its Student-t interval), with two
// fields or more parallel coordinates whose brushed runs can be compared, the runs best first,
// and the figure's exports. Every number is the API's (GET /api/sweeps/{id}). The page follows
// the run-list stream and fetches the view again when one of its runs changes what it shows.
import { api, urls } from "../api";
import { reportConnection } from "../banners";
import { clear, debounce, empty, errorBox, exportLink, h, loading } from "../dom";
import { date } from "../format";
import { parallelCoordinates } from "../parcoords";
import { compareHash, sweepHash } from "../router";
import { SseClient } from "../sse";
import { fieldChart, valueText } from "../sweep-chart";
import type { RunState, SweepField, SweepView } from "../types";

// GET /api/sweeps/{id}'s metric choices (backend/sweep_view.py METRICS), the default first.
export const SWEEP_METRICS: [string, string][] = [
  ["test_spl", "test SPL (best val checkpoint)"],
  ["test_sr", "test SR (best val checkpoint)"],
  ["test_sna", "test SNA (best val checkpoint)"],
  ["val_spl", "last val SPL"],
  ["val_sr", "last val SR"],
  ["val_sna", "last val SNA"],
];

const fmt = (v: number | null | undefined, digits = 1) => (v === null || v === undefined ? "—" : v.toFixed(digits));

export function mountSweeps(root: HTMLElement): () => void {
  let disposed = false;
  root.append(h("div", { class: "page-head" }, h("h1", {}, "Sweeps"), h("a", { class: "btn", href: "#/launch" }, "Launch a sweep")));
  const box = h("div", {}, loading("Loading the sweeps…"));
  root.append(box);
  const start = () =>
    api
      .sweeps()
      .then((sweeps) => {
        if (disposed) return;
        clear(box);
        if (!sweeps.length) {
          box.append(empty("No sweep yet: queue one on the ", h("a", { href: "#/launch" }, "Launch page"), " (a grid row or a sweep preset such as beta_init)."));
          return;
        }
        const rows = sweeps.map((s) =>
          h(
            "tr",
            { "data-sweep-id": s.id },
            h("td", {}, h("a", { href: sweepHash(s.id) }, `#${s.id} ${s.name}`)),
            h("td", {}, s.fields.join(", ") || "(seeds only)"),
            h("td", { class: "num" }, s.seeds),
            h("td", { class: "num" }, `${s.finished} / ${s.runs}`),
            h("td", {}, s.preset ?? "—"),
            h("td", {}, date(s.created_at)),
          ),
        );
        box.append(
          h(
            "div",
            { class: "card table-wrap" },
            h(
              "table",
              { class: "data", id: "sweeps" },
              h("thead", {}, h("tr", {}, ...["Sweep", "Swept fields", "Seeds", "Finished", "Preset", "Created"].map((t) => h("th", {}, t)))),
              h("tbody", {}, ...rows),
            ),
          ),
        );
      })
      .catch((err) => {
        if (disposed) return;
        clear(box);
        box.append(errorBox(err, start));
      });
  void start();
  return () => {
    disposed = true;
  };
}

export function mountSweep(root: HTMLElement, id: number, params: URLSearchParams): () => void {
  let disposed = false;
  let metric = SWEEP_METRICS.some(([m]) => m === params.get("metric")) ? params.get("metric")! : "test_spl";
  const title = h("h1", {}, `Sweep #${id}`);
  const metricSel = h("select", { id: "sweep-metric", "aria-label": "metric" }, ...SWEEP_METRICS.map(([m, label]) => h("option", { value: m }, label)));
  metricSel.value = metric;
  metricSel.addEventListener("change", () => {
    metric = metricSel.value;
    history.replaceState(null, "", sweepHash(id, metric));
    void load();
  });
  const about = h("p", { class: "field-hint", id: "sweep-about" });
  const body = h("div", {}, loading("Loading the sweep…"));
  root.append(h("div", { class: "page-head" }, title, h("label", { class: "sweep-metric" }, "metric ", metricSel)), about, body);

  // What the stream last said of each run of the view; a change of what the view shows of a
  // run (its status; its val checks for a val metric) fetches the view again, unless the user
  // is brushing the parallel coordinates: then a button offers it, so the brush is not lost.
  let statuses = new Map<number, string>(); // the runs of the view shown, with their status
  const seen = new Map<number, string>();
  let brushing = false;
  let recheck = false; // this fetch is the one more that a stream ahead of the view asked for
  let refreshOffer: HTMLElement | null = null;
  // A phase without its count ("val check of update 200: 240 / 500 episodes" moves every 2 s).
  const shown = (s: RunState) => (metric.startsWith("val_") ? `${s.status}|${(s.phase ?? "").split(":")[0]}|${s.best_val_spl}` : s.status);
  const refresh = debounce(() => {
    if (brushing && refreshOffer) refreshOffer.hidden = false;
    else void load();
  }, 1500);
  const stream = new SseClient({
    url: "/api/events",
    events: {
      runs: (states: RunState[]) => onStates(states),
      run: (state: RunState) => onStates([state]),
    },
    onState: reportConnection,
  });

  function onStates(states: RunState[]): void {
    let changed = false;
    for (const s of states) {
      const now = shown(s);
      const before = seen.get(s.id);
      seen.set(s.id, now);
      if (!statuses.has(s.id)) continue; // not a run of this sweep (or the view is not in yet)
      // First word of a run: against the status the view shows (the stream's snapshot can
      // come after the view was fetched); then against what the stream said before.
      if (before === undefined ? statuses.get(s.id) !== s.status : before !== now) changed = true;
    }
    if (changed) refresh();
  }

  async function load(): Promise<void> {
    try {
      const view = await api.sweepView(id, metric);
      if (disposed || view.metric !== metric) return;
      statuses = new Map(view.runs.map((r) => [r.id, r.status]));
      // A run the view shows with another status than the stream said: the stream's word may
      // be newer (it came while the view was fetched): fetch once more; if they still differ,
      // the view is (the stream's newer word is on its way) and the next word is read against it.
      const behind = view.runs.filter((r) => seen.has(r.id) && seen.get(r.id)!.split("|")[0] !== r.status);
      render(view);
      if (behind.length && !recheck) {
        recheck = true;
        refresh();
      } else {
        recheck = false;
        for (const r of behind) seen.delete(r.id);
      }
    } catch (err) {
      if (disposed) return;
      clear(body);
      body.append(errorBox(err, () => void load()));
    }
  }

  function render(view: SweepView): void {
    title.textContent = `Sweep #${view.id} · ${view.name}`;
    const grid = Object.entries(view.grid)
      .map(([k, vs]) => `${k} = ${vs.map(valueText).join(", ")}`)
      .join("; ");
    about.textContent =
      `${view.preset ? `Preset ${view.preset}; ` : ""}${grid || "no grid"}${view.seeds > 1 ? ` × ${view.seeds} seeds` : ""}. ` +
      `${view.scored} of ${view.runs.length} runs scored on ${view.metric_label}, in %; intervals: ${view.interval}. An interval is drawn cut at 0–100 %, where runs can be; the tables give its numbers.`;
    clear(body);
    const scoredIds = view.runs.filter((r) => r.metric !== null).map((r) => r.id).sort((a, b) => a - b);

    const charts = h("section", { class: "card", id: "sweep-fields" }, h("h2", {}, view.fields.length ? `${view.metric_label} against each swept field` : "Every run (the sweep only varies the seed)"));
    if (!view.scored) charts.append(empty("No run of this sweep has a score on this metric yet: they are queued, running, or not evaluated."));
    else if (view.fields.length) {
      const grid = h("div", { class: "sweep-charts" });
      for (const f of view.per_field) grid.append(h("div", { class: "sweep-field" }, h("h3", {}, f.field), fieldChart(f, view.metric_label), statsTable(f)));
      charts.append(grid);
    } else {
      charts.append(statsTable({ field: "all runs", values: [{ ...view.overall, value: "all" }] }));
    }
    if (view.scored && view.fields.length) {
      charts.append(
        h(
          "div",
          { class: "exports", id: "sweep-exports" },
          h("span", { class: "exports-label" }, "Export figure:"),
          ...["pdf", "svg", "png", "csv"].map((f) => exportLink(`sweep-${view.id}`, f, urls.sweepFigure(f, { sweep: view.id, metric: view.metric }))),
        ),
      );
    }
    body.append(charts);

    const compare = h("a", { id: "sweep-compare", class: "btn btn-primary btn-small" }, "Compare");
    const selection = h("span", { id: "sweep-selection", class: "muted", "aria-live": "polite" });
    const setCompare = (ids: number[]) => {
      compare.textContent = `Compare ${ids.length} run${ids.length === 1 ? "" : "s"}`;
      if (ids.length) compare.setAttribute("href", compareHash(ids));
      else compare.removeAttribute("href");
      compare.classList.toggle("disabled", !ids.length);
      compare.setAttribute("aria-disabled", String(!ids.length));
    };
    const table = runsTable(view);
    brushing = false;
    refreshOffer = h("button", { class: "btn btn-small", id: "sweep-refresh", hidden: true, onclick: () => void load() }, "Runs changed: show them");
    const select = (ids: number[] | null) => {
      brushing = ids !== null;
      const kept = new Set(ids ?? []);
      for (const tr of table.querySelectorAll<HTMLTableRowElement>("tbody tr")) tr.classList.toggle("selected", kept.has(Number(tr.dataset.runId)));
      selection.textContent = ids === null ? "Drag along an axis to select runs." : `${ids.length} run${ids.length === 1 ? "" : "s"} selected`;
      setCompare(ids === null ? scoredIds : [...ids].sort((a, b) => a - b));
    };
    if (view.fields.length >= 2 && view.scored) {
      const pc = parallelCoordinates(view, select);
      body.append(
        h(
          "section",
          { class: "card", id: "sweep-parallel" },
          h("h2", {}, "Parallel coordinates"),
          h("p", { class: "field-hint" }, "One line per scored run across the swept fields and the metric; drag along an axis to keep the runs in that range (on several axes: in all of them), then compare them."),
          h("div", { class: "pc-wrap" }, pc.element),
        ),
      );
    }
    body.append(h("section", { class: "card" }, h("div", { class: "section-head" }, h("h2", {}, "Runs, best first"), h("div", { class: "sweep-actions" }, refreshOffer, selection, compare)), h("div", { class: "table-wrap" }, table)));
    select(null);
    if (view.fields.length < 2) selection.textContent = "";
  }

  void load();
  return () => {
    disposed = true;
    refresh.cancel();
    stream.close();
  };
}

/** Per value of a field: n, the mean and its interval (the numbers the chart draws). */
function statsTable(field: SweepField): HTMLElement {
  return h(
    "table",
    { class: "data compact sweep-stats", "data-field": field.field },
    h("thead", {}, h("tr", {}, h("th", {}, field.field), h("th", { class: "num" }, "n"), h("th", { class: "num" }, "mean"), h("th", { class: "num" }, "95 % interval"), h("th", {}, "runs (seed: score)"))),
    h(
      "tbody",
      {},
      ...field.values.map((v) =>
        h(
          "tr",
          { "data-value": valueText(v.value) },
          h("td", {}, valueText(v.value)),
          h("td", { class: "num" }, v.n),
          h("td", { class: "num sweep-mean-cell" }, fmt(v.mean)),
          h("td", { class: "num sweep-interval-cell" }, v.n > 1 ? `[${fmt(v.low)}, ${fmt(v.high)}]` : "—"),
          h("td", { class: "sweep-points-cell" }, v.points.map((p) => `#${p.run} s${p.seed}: ${fmt(p.metric)}`).join(", ") || "—"),
        ),
      ),
    ),
  );
}

function runsTable(view: SweepView): HTMLTableElement {
  return h(
    "table",
    { class: "data", id: "sweep-table" },
    h("thead", {}, h("tr", {}, h("th", {}, "Run"), h("th", { class: "num" }, "seed"), ...view.fields.map((f) => h("th", { "data-field": f }, f)), h("th", { class: "num" }, `${view.metric_label} (%)`), h("th", {}, "status"))),
    h(
      "tbody",
      {},
      ...view.runs.map((r) =>
        h(
          "tr",
          { "data-run-id": r.id },
          h("td", {}, h("a", { href: `#/run/${r.id}` }, `#${r.id} ${r.name}`)),
          h("td", { class: "num" }, r.seed),
          ...view.fields.map((f) => h("td", { "data-field": f }, valueText(r.values[f]))),
          h("td", { class: "num sweep-run-metric" }, fmt(r.metric)),
          h("td", {}, h("span", { class: `badge status-${r.status}` }, r.status)),
        ),
      ),
    ),
  );
}
