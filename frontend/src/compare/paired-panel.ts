// The paired comparison of two groups of runs (cells of the results table): A minus B on the
// episodes both were evaluated on, Welch over seeds, equivalence within a margin, a forest plot.
import { api, ApiError, urls } from "../api";
import { clear, empty, errorBox, exportLink, h, loading } from "../dom";
import { forestPlot } from "../forest";
import type { Panel } from "../panel";
import type { Comparison, ResultsTable, TableCell } from "../types";

/** The groups, metric and margin compared: the page keeps them while it lives (a new split
 * keeps the choice). */
export interface PairedChoice {
  a: string;
  b: string;
  metric: string;
  margin: number;
}

export function pairedPanel(pairedBox: HTMLElement, table: ResultsTable, paired: PairedChoice, isDisposed: () => boolean): Panel {
  let pairedSeq = 0;
  let stopped = false;
  const disposed = () => stopped || isDisposed();
  clear(pairedBox);
  const options: { key: string; label: string; runs: number[]; unmeasured: string[] }[] = [];
  for (const row of table.rows) {
    for (const sounds of ["heard", "unheard"] as const) {
      const cell = row.cells[sounds];
      if (cell) options.push({ key: `${row.label}|${sounds}`, label: `${row.label}, ${sounds} (${cell.n} run${cell.n === 1 ? "" : "s"})`, runs: cell.runs, unmeasured: unmeasured(cell) });
    }
  }
  if (options.length < 2) {
    pairedBox.append(empty(`A comparison needs two groups of runs evaluated on ${table.split}; these runs make ${options.length}.`));
    return { destroy: () => (stopped = true) };
  }
  const keys = options.map((o) => o.key);
  if (!keys.includes(paired.a)) paired.a = (options.find((o) => o.key.startsWith("CRFN")) ?? options[0]).key;
  if (!keys.includes(paired.b) || paired.b === paired.a) {
    const sounds = paired.a.split("|")[1];
    const rest = options.filter((o) => o.key !== paired.a);
    paired.b = (rest.find((o) => o.key.startsWith("AV-Nav") && o.key.endsWith(sounds)) ?? rest.find((o) => o.key.endsWith(sounds)) ?? rest[0]).key;
  }
  const select = (id: string, value: string, set: (v: string) => void) => {
    const el = h("select", { id, "aria-label": id });
    for (const o of options) el.append(h("option", { value: o.key, selected: o.key === value }, o.label));
    el.addEventListener("change", () => {
      set(el.value);
      syncMetric();
      void loadPaired();
    });
    return el;
  };
  const metric = h("select", { id: "paired-metric", "aria-label": "metric" }, ...["spl", "sr", "sna"].map((m) => h("option", { value: m, selected: m === paired.metric }, m.toUpperCase())));
  metric.addEventListener("change", () => {
    paired.metric = metric.value;
    void loadPaired();
  });
  /** A metric one of the two groups did not measure (runs trained elsewhere without SNA)
   * cannot be compared: not offered, and SPL instead if it was chosen. */
  function syncMetric(): void {
    const missing = new Set([paired.a, paired.b].flatMap((k) => options.find((o) => o.key === k)?.unmeasured ?? []));
    for (const opt of metric.querySelectorAll("option")) {
      opt.disabled = missing.has(opt.value);
      opt.title = opt.disabled ? `${opt.value.toUpperCase()} was not measured by every run of these groups` : "";
    }
    if (missing.has(paired.metric)) paired.metric = "spl";
    metric.value = paired.metric;
  }
  syncMetric();
  const margin = h("input", { id: "paired-margin", type: "number", min: 0.1, step: 0.5, value: String(paired.margin), "aria-label": "equivalence margin" });
  margin.addEventListener("change", () => {
    const m = Number(margin.value);
    if (Number.isFinite(m) && m > 0) paired.margin = m;
    void loadPaired();
  });
  const result = h("div", { id: "paired-result" });
  pairedBox.append(
    h(
      "div",
      { class: "toolbar" },
      h("label", {}, "A ", select("paired-a", paired.a, (x) => (paired.a = x))),
      h("label", {}, "minus B ", select("paired-b", paired.b, (x) => (paired.b = x))),
      h("label", {}, "metric ", metric),
      h("label", {}, "margin ± ", margin, " points"),
    ),
    result,
  );

  async function loadPaired(): Promise<void> {
    const seq = ++pairedSeq;
    const a = options.find((o) => o.key === paired.a)!;
    const b = options.find((o) => o.key === paired.b)!;
    clear(result);
    if (a.key === b.key) {
      result.append(empty("Pick two different groups."));
      return;
    }
    result.append(loading("Comparing…"));
    try {
      const c = await api.compare(a.runs, b.runs, paired.metric, table.split, paired.margin);
      if (disposed() || seq !== pairedSeq) return;
      clear(result);
      const verdict = c.significant ? "verdict-significant" : c.equivalent ? "verdict-equivalent" : "verdict-open";
      const poi = c.probability_of_improvement;
      result.append(
        h("p", { id: "paired-verdict", class: `paired-verdict ${verdict}` }, c.sentence + "."),
        sensitivityNote(c),
        forestPlot(c),
        h(
          "div",
          { class: "field-hint" },
          `n = ${c.n_a} vs ${c.n_b} runs, ${c.episodes} shared ${c.split} episodes per run, ${c.draws.join("/")} draw(s); ` +
            `equivalence p = ${c.p_equivalence.toPrecision(2)}; P(A > B) = ${poi.mean.toFixed(2)} [${poi.low.toFixed(2)}, ${poi.high.toFixed(2)}] over runs. ` +
            `Checkpoints: ${Object.entries(c.checkpoints).map(([r, u]) => `#${r} @ ${u}`).join(", ")}.`,
        ),
        pairedExports(a.runs, b.runs, paired.metric, table.split, paired.margin),
      );
    } catch (err) {
      if (disposed() || seq !== pairedSeq) return;
      clear(result);
      result.append(refusal(err) ?? errorBox(err, () => void loadPaired()));
    }
  }
  void loadPaired();
  return { destroy: () => (stopped = true) };
}

/** Download buttons for the verdict as a paper cites it: the forest plot and the LaTeX table,
 * of exactly the comparison shown (the same a, b, metric, split and margin). */
export function pairedExports(a: number[], b: number[], metric: string, split: string, margin: number): HTMLElement {
  const query = { a: a.join(","), b: b.join(","), metric, split, margin };
  return h(
    "div",
    { class: "exports", id: "paired-exports" },
    h("span", { class: "exports-label" }, "Export verdict:"),
    h("span", { class: "muted" }, "forest plot"),
    ...["pdf", "svg", "png", "csv"].map((f) => exportLink("paired", f, urls.paired(f, query))),
    h("span", { class: "muted" }, "table"),
    exportLink("paired", "tex", urls.paired("tex", query), "LaTeX"),
  );
}

/** The paired metrics (spl, sr, sna) a cell has no number for: a run of it did not measure it. */
export function unmeasured(cell: TableCell): string[] {
  return (["spl", "sr", "sna"] as const).filter((m) => cell[m === "sr" ? "success" : m] === null);
}

/**
 * A comparison the API refuses (409: the groups share no episode ids, mix datasets, one has no
 * evaluation on the split...): its reason, as the API words it, with nothing to retry.
 */
export function refusal(err: unknown): HTMLElement | null {
  if (!(err instanceof ApiError) || err.status !== 409) return null;
  return h("div", { id: "paired-refusal", class: "state state-refused", role: "status" }, h("strong", {}, "Not comparable: "), err.detail);
}

/** What a test over these seeds can find at all, so that "not significant" is read against
 * it: with few seeds and a wide spread, only a large difference would have shown. */
function sensitivityNote(c: Comparison): HTMLElement {
  const { seed_sd: sd, detectable, power } = c.sensitivity;
  if (sd == null || detectable == null) return h("span", { hidden: true });
  const pct = Math.round(100 * power);
  return h(
    "p",
    { id: "paired-sensitivity", class: "field-hint" },
    `With this spread between seeds (SD ${sd.toFixed(1)} points), ${c.n_a} vs ${c.n_b} seeds find a true ` +
      `difference with ${pct} % power only if it is at least ${detectable.toFixed(1)} points.`,
  );
}
