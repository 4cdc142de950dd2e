// The paper's numbers for one run: SPL / SR / SNA of every val check, in %, each with its 95 %
// interval over episodes (GET /api/runs/{id}/evaluations), as a chart with bands and a table.
// Refreshed when the run's stream brings new val episodes. A run whose val records are not in
// this database (an imported result bundle keeps the test split's) is drawn from its val/*
// metrics instead: the same means, without intervals, and said so.
import { api } from "./api";
import { Chart, PALETTE, withAlpha, type ChartData, type LineDef } from "./charts";
import { clear, empty, errorBox, h } from "./dom";
import type { Evaluation, Metrics } from "./types";
import type { Panel } from "./panel";

const METRICS = [
  ["spl", "SPL"],
  ["success", "SR"],
  ["sna", "SNA"],
] as const;

// The val/* metric each column is logged as (fractions, where evaluations are in %).
const SERIES = { spl: "val/spl", success: "val/sr", sna: "val/sna" } as const;

const EPISODES_NOTE =
  "Each val check: the mean over its episodes (draws averaged), shaded and in brackets its 95 % Student-t interval over episodes, " +
  "clipped to [0, 100] % (a proportion cannot leave it; the clipped interval is not a Wilson one).";
const METRICS_NOTE =
  "From the run's val/* metrics: this database holds no val episodes of the run (a result bundle keeps the test split's; `avnav bundle export --all-episodes` keeps them all), so no intervals.";

/** A val check as the table draws it: from episodes (with intervals) or from the metrics (none). */
type ValRow = Omit<Evaluation, "episodes" | "draws"> & { episodes: number | null; draws: number | null };

/**
 * Val checks from a run's val/* series, in %, when no val episodes are stored: one row per
 * update of val/spl, no intervals, a metric not logged at that update NaN (drawn "—"), episodes
 * and draws unknown.
 */
/** A row's update as the table says it: a script's episodes logged without a checkpoint are a
 * row of their own (checkpoint null), beside a numbered evaluation of the same update. */
export function updateLabel(r: Pick<ValRow, "update" | "checkpoint">): string {
  return r.checkpoint === null ? `${r.update} (no checkpoint)` : String(r.update);
}

export function rowsFromSeries(m: Metrics): ValRow[] {
  const byKey = new Map(m.series.map((s) => [s.key, new Map(s.x.map((x, i) => [x, s.y[i]]))]));
  const spl = byKey.get(SERIES.spl);
  if (!spl) return [];
  const rows: ValRow[] = [];
  for (const [update, value] of [...spl].sort((a, b) => a[0] - b[0])) {
    const success = byKey.get(SERIES.success)?.get(update) ?? NaN;
    const sna = byKey.get(SERIES.sna)?.get(update) ?? NaN;
    const row = { update, episodes: null, draws: null } as ValRow;
    for (const [key, v] of [["spl", value], ["success", success], ["sna", sna]] as const) {
      Object.assign(row, { [key]: 100 * v, [`${key}_low`]: NaN, [`${key}_high`]: NaN });
    }
    rows.push(row);
  }
  return rows;
}

export interface ValPanel extends Panel {
  /** Fetch again (debounced): a val check may have finished. */
  refresh(): void;
}

/** A number to draw (null, NaN: "—", never "NaN" or "null"). */
function finite(v: number | null | undefined): v is number {
  return typeof v === "number" && Number.isFinite(v);
}

const EXTERNAL_NOTE = "From the run's val/* curves: it logged no val episodes, so no intervals.";

export interface ValOptions {
  /** How many val checks there are, after each load (a run trained elsewhere shows the panel
   * only when it has some). */
  onRows?: (n: number) => void;
  /** What the checks' x is: the update here; a run trained elsewhere may count otherwise (a
   * SoundSpaces checkpoint index). */
  xLabel?: string;
  /** A run trained elsewhere: no bundle to export its val episodes from. */
  external?: boolean;
}

export function valPanel(runId: number, root: HTMLElement, options: ValOptions = {}): ValPanel {
  const { onRows, xLabel = "update", external = false } = options;
  let disposed = false;
  let chart: Chart | null = null;
  let timer: ReturnType<typeof setTimeout> | null = null;
  const chartEl = h("div", { id: "chart-val", class: "chart-card" });
  const tableBox = h("div", { class: "table-wrap" });
  const note = h("div", { class: "field-hint", id: "val-note" }, EPISODES_NOTE);
  root.append(chartEl, tableBox, note);

  async function load(): Promise<void> {
    let rows: ValRow[];
    let fromMetrics = false;
    try {
      rows = await api.evaluations(runId, "val");
      if (!rows.length) {
        rows = rowsFromSeries(await api.metrics(runId, Object.values(SERIES)));
        fromMetrics = rows.length > 0;
      }
    } catch (err) {
      if (disposed) return;
      clear(tableBox);
      tableBox.append(errorBox(err, () => void load()));
      return;
    }
    if (disposed) return;
    chartEl.dataset.points = String(rows.length);
    onRows?.(rows.length);
    if (!rows.length) {
      clear(tableBox);
      tableBox.append(empty("No val check yet: the first comes at the run's first eval_interval."));
      return;
    }
    note.textContent = fromMetrics ? (external ? EXTERNAL_NOTE : METRICS_NOTE) : EPISODES_NOTE;
    draw(rows);
    table(rows, !fromMetrics);
  }

  function draw(rows: ValRow[]): void {
    if (!chart) {
      const lines: LineDef[] = [];
      const bands = [];
      for (const [i, [, name]] of METRICS.entries()) {
        const color = PALETTE[i];
        lines.push({ label: `val ${name} (%)`, color, width: 2 });
        lines.push({ label: `${name} high`, color: withAlpha(color, 0.25), width: 0.5, legend: false });
        lines.push({ label: `${name} low`, color: withAlpha(color, 0.25), width: 0.5, legend: false });
        bands.push({ upper: 3 * i + 1, lower: 3 * i + 2, color: withAlpha(color, 0.12) });
      }
      chart = new Chart(chartEl, { title: "val checks", xLabel, height: 240, lines, bands });
    }
    const data: ChartData = [rows.map((r) => r.update)];
    for (const [key] of METRICS) {
      const bound = (v: number | null) => (finite(v) ? v : null);
      data.push(rows.map((r) => bound(r[key])), rows.map((r) => bound(r[`${key}_high`])), rows.map((r) => bound(r[`${key}_low`])));
    }
    chart.setData(data);
  }

  function table(rows: ValRow[], intervals: boolean): void {
    const interval = (r: ValRow, key: (typeof METRICS)[number][0]) => {
      const [low, high] = [r[`${key}_low`], r[`${key}_high`]];
      return finite(low) && finite(high) ? ` [${low.toFixed(1)}, ${high.toFixed(1)}]` : "";
    };
    const cell = (r: ValRow, key: (typeof METRICS)[number][0]) => {
      const v = r[key];
      return h("td", { class: "num", "data-metric": key }, finite(v) ? `${v.toFixed(1)}${interval(r, key)}` : "—");
    };
    const count = (n: number | null) => h("td", { class: "num" }, n === null ? "—" : String(n));
    clear(tableBox);
    tableBox.append(
      h(
        "table",
        { id: "val-table", class: "data compact" },
        h("thead", {}, h("tr", {}, ...[xLabel, "episodes", "draws", ...METRICS.map(([, n]) => `${n} (%)${intervals ? " [95 % CI]" : ""}`)].map((t) => h("th", { class: "num" }, t)))),
        h(
          "tbody",
          {},
          rows.map((r) =>
            h("tr", { "data-update": String(r.update) }, h("td", { class: "num" }, updateLabel(r)), count(r.episodes), count(r.draws), ...METRICS.map(([k]) => cell(r, k))),
          ),
        ),
      ),
    );
  }

  void load();
  return {
    refresh() {
      if (timer) clearTimeout(timer);
      timer = setTimeout(() => void load(), 2000);
    },
    destroy() {
      disposed = true;
      if (timer) clearTimeout(timer);
      chart?.destroy();
    },
  };
}
