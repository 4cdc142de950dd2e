// The compare page's tables: the paper's results table (Table 1), the modality probes and
// their exports; the results table's cells feed the paired comparison.
import { api, urls } from "../api";
import { clear, empty, errorBox, exportLink, h, loading } from "../dom";
import { meanPm } from "../format";
import type { Panel } from "../panel";
import type { ResultsTable, RunDetail, TableCell } from "../types";
import { pairedPanel } from "./paired-panel";
import type { CompareView } from "./view";

export interface ResultsPanel extends Panel {
  /** Fetch again (the split changed). */
  reload(): void;
}

export function resultsPanel(
  resultsBox: HTMLElement,
  probeAudio: HTMLElement,
  probeVisual: HTMLElement,
  pairedBox: HTMLElement,
  runIds: number[],
  v: CompareView,
  /** The runs' details (the paired panel groups and checks them by their configs). */
  details: Promise<Map<number, RunDetail>>,
  onView: () => void,
  isDisposed: () => boolean,
): ResultsPanel {
  const tableExports = h("div", { class: "exports" });
  const tablesBox = h("div", {});
  resultsBox.append(tablesBox, tableExports);
  let paired: Panel | null = null;
  const disposed = isDisposed;

  async function loadTables(): Promise<void> {
    const targets: [HTMLElement, "audio" | "visual" | undefined, string][] = [
      [tablesBox, undefined, "No evaluated runs among these yet (results come from each run's latest evaluation)."],
      [probeAudio, "audio", "no probe results"],
      [probeVisual, "visual", "no probe results"],
    ];
    for (const [box] of targets) {
      clear(box);
      box.append(loading("Loading…"));
    }
    renderExports();
    await Promise.all(
      targets.map(async ([box, blank, none]) => {
        try {
          const table = await api.table(runIds, v.split, blank);
          if (disposed()) return;
          clear(box);
          // The results table is always drawn (its id is a stable hook); empty probes say so.
          if (!blank || table.rows.length) box.append(resultsTable(table, blank ? `probe-${blank}` : "results", none));
          else box.append(empty(none));
          if (!blank) {
            // The runs were asked at the same time as the tables (the page's first request).
            details.then(
              (runs) => {
                if (disposed()) return;
                paired?.destroy();
                paired = pairedPanel(pairedBox, table, v, runs, onView, isDisposed);
              },
              () => undefined, // the page says it, above the curves
            );
          }
        } catch (err) {
          if (disposed()) return;
          clear(box);
          box.append(errorBox(err, () => void loadTables()));
        }
      }),
    );
  }

  function renderExports(): void {
    const ids = runIds.join(",");
    const tab = (name: "results" | "probe-audio" | "probe-visual", fmt: string, text: string) =>
      exportLink(name, fmt, urls.table(name, fmt, { runs: ids, split: v.split }), text);
    clear(tableExports);
    // Every table the API exports, in every format it writes.
    const formats = [["tex", "LaTeX"], ["csv", "CSV"], ["json", "JSON"]] as const;
    tableExports.append(
      h("span", { class: "exports-label" }, "Export table:"),
      ...formats.map(([fmt, text]) => tab("results", fmt, text)),
      h("span", { class: "muted" }, "probes"),
      ...(["audio", "visual"] as const).flatMap((blank) => formats.map(([fmt, text]) => tab(`probe-${blank}`, fmt, `${blank} ${text}`))),
    );
  }

  void loadTables();
  return {
    reload: () => void loadTables(),
    destroy: () => paired?.destroy(),
  };
}

function cellText(cell: TableCell | undefined, metric: "spl" | "success" | "sna"): HTMLElement {
  if (!cell) return h("td", { class: "num muted" }, "—");
  const name = { spl: "SPL", success: "SR", sna: "SNA" }[metric];
  if (cell[metric] === null) return h("td", { class: "num muted", "data-metric": metric, title: `${name} not measured by every run of this cell (a run trained elsewhere may not log it)` }, "—");
  const mean = cell[metric];
  const ci = cell[`${metric}_ci95` as const];
  const title =
    `${cell.n} run${cell.n === 1 ? "" : "s"}, ${cell.episodes.join("/")} episodes, ${cell.draws.join("/")} draw(s), ` +
    `checkpoints ${cell.checkpoints.map((u) => u ?? "not numbered").join(", ")}; interval over ${cell.over}`;
  return h(
    "td",
    { class: cell.n === 1 ? "num one-seed" : "num", "data-metric": metric, title },
    meanPm(mean, ci),
    cell.n === 1 ? h("sup", { class: "one-seed-mark", title: cell.note ?? "" }, "†") : null,
  );
}

function resultsTable(table: ResultsTable, id: string, none: string): HTMLElement {
  const metrics = ["spl", "success", "sna"] as const;
  const head1 = h(
    "tr",
    {},
    h("th", { rowspan: 2, scope: "col" }, "Method"),
    h("th", { colspan: 3, scope: "colgroup", class: "group-head" }, "Heard"),
    h("th", { colspan: 3, scope: "colgroup", class: "group-head" }, "Unheard"),
    h("th", { rowspan: 2, scope: "col" }, "Runs"),
  );
  const head2 = h("tr", {}, ...["SPL", "SR", "SNA", "SPL", "SR", "SNA"].map((t, i) => h("th", { scope: "col", class: "num" + (i === 3 ? " group-start" : "") }, t)));
  const tbody = h("tbody", {});
  if (!table.rows.length) tbody.append(h("tr", { class: "empty-row" }, h("td", { colspan: 8, class: "muted" }, none)));
  for (const row of table.rows) {
    tbody.append(
      h(
        "tr",
        {},
        h("th", { scope: "row" }, row.label),
        ...metrics.map((m) => cellText(row.cells.heard, m)),
        ...metrics.map((m, i) => {
          const td = cellText(row.cells.unheard, m);
          if (i === 0) td.classList.add("group-start");
          return td;
        }),
        h("td", { class: "runs-cell" }, ...row.runs.map((r) => h("a", { href: `#/run/${r}` }, `#${r}`))),
      ),
    );
  }
  return h(
    "div",
    { class: "table-wrap" },
    h("table", { id, class: "data results" }, h("thead", {}, head1, head2), tbody),
    h(
      "div",
      { class: "field-hint", id: `${id}-protocol` },
      `Percent, mean ± ${table.interval}: ${table.protocol}.` +
        (table.rows.some((r) => Object.values(r.cells).some((c) => c?.n === 1)) ? " † one seed: the interval is over that run's episodes, not over seeds." : ""),
    ),
  );
}
