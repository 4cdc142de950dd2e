// The paper's numbers for one run: SPL / SR / SNA of every val check, in %, each with its 95 %
// interval over episodes (GET /api/runs/{id}/evaluations), as a chart with bands and a table.
// Refreshed when the run's stream brings new val episodes.
import { api } from "./api";
import { Chart, PALETTE, withAlpha, type ChartData, type LineDef } from "./charts";
import { clear, empty, errorBox, h } from "./dom";
import type { Evaluation } from "./types";
import type { Panel } from "./panel";

const METRICS = [
  ["spl", "SPL"],
  ["success", "SR"],
  ["sna", "SNA"],
] as const;

export interface ValPanel extends Panel {
  /** Fetch again (debounced): a val check may have finished. */
  refresh(): void;
}

export function valPanel(runId: number, root: HTMLElement): ValPanel {
  let disposed = false;
  let chart: Chart | null = null;
  let timer: ReturnType<typeof setTimeout> | null = null;
  const chartEl = h("div", { id: "chart-val", class: "chart-card" });
  const tableBox = h("div", { class: "table-wrap" });
  const note = h("div", { class: "field-hint" }, "Each val check: the mean over its episodes (draws averaged), shaded and in brackets its 95 % Student-t interval over episodes.");
  root.append(chartEl, tableBox, note);

  async function load(): Promise<void> {
    let rows: Evaluation[];
    try {
      rows = await api.evaluations(runId, "val");
    } catch (err) {
      if (disposed) return;
      clear(tableBox);
      tableBox.append(errorBox(err, () => void load()));
      return;
    }
    if (disposed) return;
    chartEl.dataset.points = String(rows.length);
    if (!rows.length) {
      clear(tableBox);
      tableBox.append(empty("No val check yet: the first comes at the run's first eval_interval."));
      return;
    }
    draw(rows);
    table(rows);
  }

  function draw(rows: Evaluation[]): void {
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
      chart = new Chart(chartEl, { title: "val checks", xLabel: "update", height: 240, lines, bands });
    }
    const data: ChartData = [rows.map((r) => r.update)];
    for (const [key] of METRICS) {
      data.push(rows.map((r) => r[key]), rows.map((r) => r[`${key}_high`]), rows.map((r) => r[`${key}_low`]));
    }
    chart.setData(data);
  }

  function table(rows: Evaluation[]): void {
    const cell = (r: Evaluation, key: (typeof METRICS)[number][0]) =>
      h("td", { class: "num", "data-metric": key }, `${r[key].toFixed(1)} [${r[`${key}_low`].toFixed(1)}, ${r[`${key}_high`].toFixed(1)}]`);
    clear(tableBox);
    tableBox.append(
      h(
        "table",
        { id: "val-table", class: "data compact" },
        h("thead", {}, h("tr", {}, ...["update", "episodes", "draws", ...METRICS.map(([, n]) => `${n} (%) [95 % CI]`)].map((t) => h("th", { class: "num" }, t)))),
        h(
          "tbody",
          {},
          rows.map((r) =>
            h("tr", { "data-update": String(r.update) }, h("td", { class: "num" }, String(r.update)), h("td", { class: "num" }, String(r.episodes)), h("td", { class: "num" }, String(r.draws)), ...METRICS.map(([k]) => cell(r, k))),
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
