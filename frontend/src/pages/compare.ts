// The compare page: curves of several runs (per run, or grouped over seeds by the server),
// the paper's results table, the modality probes, and figure/table exports.
import { api, mapLimit, memoized, urls } from "../api";
import { Chart, colorAt, withAlpha, type ChartData, type LineDef } from "../charts";
import { clear, empty, errorBox, exportLink, h, loading } from "../dom";
import { forestPlot } from "../forest";
import { runLabels } from "../grouping";
import { compareHash } from "../router";
import { align, ema } from "../series";
import type { Axis, Band, Curves, ResultsTable, RunDetail, Series, TableCell } from "../types";
import { selection } from "./runs";

const MAX_OVERLAY = 40; // per-run curves past this are unreadable: grouped mode is for many runs
const DEFAULT_KEYS = ["train/spl", "val/spl", "train/success", "train/return"];

type Mode = "runs" | "groups";

interface View {
  key: string;
  mode: Mode;
  band: Band;
  axis: Axis;
  smooth: number;
  split: "val" | "test";
}

export function mountCompare(root: HTMLElement, ids: number[], params: URLSearchParams): () => void {
  let disposed = false;
  let chart: Chart | null = null;
  let chartSignature = "";
  const v: View = {
    key: params.get("key") ?? "",
    mode: params.get("mode") === "groups" ? "groups" : "runs",
    band: params.get("band") === "ci95" ? "ci95" : "std",
    axis: params.get("axis") === "env_steps" ? "env_steps" : "update",
    smooth: clampSmooth(Number(params.get("smooth") ?? 0)),
    split: params.get("split") === "val" ? "val" : "test",
  };

  if (!ids.length) {
    root.append(
      h("div", { class: "page-head" }, h("h1", {}, "Compare")),
      empty(
        "Select runs on the ",
        h("a", { href: "#/runs" }, "Runs page"),
        " and press Compare.",
        selection.size ? h("div", {}, h("a", { class: "btn btn-primary", href: compareHash([...selection].sort((a, b) => a - b)) }, `Compare the ${selection.size} selected`)) : null,
      ),
    );
    return () => undefined;
  }

  const headBox = h("div", { class: "page-head" }, h("h1", {}, `Compare ${ids.length} run${ids.length === 1 ? "" : "s"}`));
  const runsBox = h("div", { class: "run-chips" });
  const controls = h("div", { class: "toolbar compare-controls" });
  const chartBox = h("div", { id: "compare-chart", class: "chart-card compare-chart" });
  const caption = h("div", { id: "band-meaning", class: "field-hint" });
  const figureExports = h("div", { class: "exports" });
  const resultsBox = h("div", {});
  const tableExports = h("div", { class: "exports" });
  const pairedBox = h("div", { id: "paired" });
  const probeAudio = h("div", {});
  const probeVisual = h("div", {});
  const splitSel = h("select", { id: "compare-split", "aria-label": "split" }, h("option", { value: "val" }, "val"), h("option", { value: "test" }, "test"));
  splitSel.value = v.split;
  splitSel.addEventListener("change", () => {
    v.split = splitSel.value as View["split"];
    saveView();
    void loadTables();
  });

  root.append(
    headBox,
    runsBox,
    h("section", { class: "card" }, h("h2", {}, "Curves"), controls, chartBox, caption, figureExports),
    h("section", { class: "card" }, h("div", { class: "section-head" }, h("h2", {}, "Results (Table 1)"), h("label", {}, "split ", splitSel)), resultsBox, tableExports),
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Paired comparison"),
      h("p", { class: "field-hint" }, "Method A minus method B on the episodes both were evaluated on: Welch's test over training seeds, equivalence (TOST) within the margin."),
      pairedBox,
    ),
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Modality probes"),
      h("p", { class: "field-hint" }, "The same evaluation with one input blanked: how much each modality carries."),
      h("div", { class: "probe-grid" }, h("div", {}, h("h3", {}, "Audio blanked"), probeAudio), h("div", {}, h("h3", {}, "Visual blanked"), probeVisual)),
    ),
  );
  chartBox.append(loading("Loading runs…"));

  let runs: RunDetail[] = [];
  let labels = new Map<number, string>();
  const cache = new Map<string, Promise<unknown>>();

  const runIds = () => runs.map((r) => r.id);

  async function start(): Promise<void> {
    // The runs' configs give the labels; a missing id is reported, the rest still compared.
    // One request for all of them (their details and the metric keys they logged).
    const batch = await api.runBatch(ids);
    if (disposed) return;
    runs = batch.runs;
    const missing = batch.missing;
    labels = runLabels(runs.map((r) => ({ id: r.id, seed: r.seed, config: r.config, method: r.method })));
    clear(runsBox);
    for (const r of runs) {
      runsBox.append(h("a", { class: "chip", href: `#/run/${r.id}`, title: labels.get(r.id) }, `#${r.id} ${r.name || ""}`));
    }
    if (missing.length) runsBox.append(h("span", { class: "state-inline-error" }, `not found: ${missing.map((m) => `#${m}`).join(", ")}`));
    if (!runs.length) {
      clear(chartBox);
      chartBox.append(empty("None of these runs exist."));
      return;
    }

    const keys = batch.keys;
    if (!v.key || !keys.includes(v.key)) v.key = DEFAULT_KEYS.find((k) => keys.includes(k)) ?? keys[0] ?? "";
    renderControls(keys);
    void loadCurves();
    void loadTables();
  }

  function renderControls(keys: string[]): void {
    clear(controls);
    const keySel = h("select", { id: "compare-key", "aria-label": "metric" });
    for (const k of keys) keySel.append(h("option", { value: k, selected: k === v.key }, k));
    if (!keys.length) keySel.append(h("option", { value: "" }, "no metrics logged yet"));
    keySel.addEventListener("change", () => update({ key: keySel.value }));

    const modeSel = h("select", { id: "compare-mode", "aria-label": "curves" });
    modeSel.append(h("option", { value: "runs" }, "one curve per run"), h("option", { value: "groups" }, "grouped over seeds (mean + band)"));
    modeSel.value = v.mode;
    modeSel.addEventListener("change", () => update({ mode: modeSel.value as Mode }));

    const bandSel = h("select", { id: "compare-band", "aria-label": "band", disabled: v.mode !== "groups" });
    bandSel.append(h("option", { value: "std" }, "band: ±1 std"), h("option", { value: "ci95" }, "band: 95 % CI"));
    bandSel.value = v.band;
    bandSel.addEventListener("change", () => update({ band: bandSel.value as Band }));

    const axisSel = h("select", { id: "compare-axis", "aria-label": "x axis" });
    axisSel.append(h("option", { value: "update" }, "x: update"), h("option", { value: "env_steps" }, "x: frames"));
    axisSel.value = v.axis;
    axisSel.addEventListener("change", () => update({ axis: axisSel.value as Axis }));

    const smoothOut = h("output", { for: "smoothing", class: "smooth-value" }, v.smooth.toFixed(2));
    const smooth = h("input", { id: "smoothing", type: "range", min: 0, max: 0.99, step: 0.01, value: String(v.smooth), "aria-label": "EMA smoothing" });
    smooth.addEventListener("input", () => {
      v.smooth = clampSmooth(Number(smooth.value));
      smoothOut.textContent = v.smooth.toFixed(2);
      saveView();
      void loadCurves(); // cached: only the smoothing is recomputed
    });

    controls.append(
      h("label", {}, "Metric ", keySel),
      modeSel,
      bandSel,
      axisSel,
      h("label", { class: "smooth" }, "EMA smoothing ", smooth, smoothOut),
    );
  }

  function update(patch: Partial<View>): void {
    Object.assign(v, patch);
    const band = controls.querySelector<HTMLSelectElement>("#compare-band");
    if (band) band.disabled = v.mode !== "groups";
    saveView();
    void loadCurves();
  }

  // The view lives in the URL (shareable), without a hashchange that would rebuild the page.
  function saveView(): void {
    const p = new URLSearchParams({ runs: ids.join(",") });
    if (v.key) p.set("key", v.key);
    if (v.mode !== "runs") p.set("mode", v.mode);
    if (v.band !== "std") p.set("band", v.band);
    if (v.axis !== "update") p.set("axis", v.axis);
    if (v.smooth) p.set("smooth", v.smooth.toFixed(2));
    if (v.split !== "test") p.set("split", v.split);
    history.replaceState(null, "", `#/compare?${p.toString().replace(/%2C/g, ",").replace(/%2F/g, "/")}`);
    renderExports();
  }

  const cached = <T>(key: string, load: () => Promise<T>) => memoized(cache, key, load);

  let curveSeq = 0;

  async function loadCurves(): Promise<void> {
    renderExports();
    const seq = ++curveSeq;
    if (!v.key) {
      setChart(null);
      clear(chartBox);
      chartBox.append(empty("These runs have logged no metrics yet."));
      return;
    }
    if (!chart) {
      clear(chartBox);
      chartBox.append(loading("Loading curves…"));
    }
    try {
      let lines: LineDef[];
      let data: ChartData;
      let bands: { upper: number; lower: number; color: string }[] = [];
      let note = "";
      if (v.mode === "groups") {
        const curves = await cached(`g|${v.key}|${v.axis}|${v.band}`, () => api.curves(runIds(), v.key, v.axis, v.band));
        if (disposed || seq !== curveSeq) return;
        ({ lines, data, bands } = groupedData(curves, v.smooth));
        caption.textContent = `Band: ${curves.band_meaning}. Smoothing (EMA ${v.smooth.toFixed(2)}) is applied to the mean and both band edges.`;
        if (!curves.groups.length) note = `no run has logged ${v.key}`;
      } else {
        const shown = runs.slice(0, MAX_OVERLAY);
        const series = await cached(`r|${v.key}|${v.axis}`, () =>
          mapLimit(shown, 6, (r) =>
            api
              .metrics(r.id, [v.key], v.axis, 1000)
              .then((m) => m.series[0])
              .catch(() => null),
          ),
        );
        if (disposed || seq !== curveSeq) return;
        ({ lines, data } = perRunData(shown, series, v.smooth));
        caption.textContent =
          (runs.length > MAX_OVERLAY ? `Showing the first ${MAX_OVERLAY} of ${runs.length} runs; grouped mode summarises all of them. ` : "") +
          (v.smooth ? `EMA smoothing ${v.smooth.toFixed(2)} (debiased).` : "Raw values (bucket means where a series is long).");
        if (data[0].length === 0) note = `no run has logged ${v.key}`;
      }
      const signature = JSON.stringify([v.mode, v.axis, lines.map((l) => l.label)]);
      if (!chart || signature !== chartSignature) {
        setChart(null);
        clear(chartBox);
        chart = new Chart(chartBox, { title: v.key, xLabel: v.axis === "update" ? "update" : "frames", height: 360, lines, bands });
        chartSignature = signature;
      }
      chart.setData(data);
      chart.setNote(note || null);
    } catch (err) {
      if (disposed || seq !== curveSeq) return;
      setChart(null);
      clear(chartBox);
      chartBox.append(errorBox(err, () => void loadCurves()));
    }
  }

  function setChart(c: Chart | null): void {
    chart?.destroy();
    chart = c;
    chartSignature = "";
  }

  function perRunData(shown: RunDetail[], series: (Series | null)[], smooth: number): { lines: LineDef[]; data: ChartData } {
    const present = shown.map((r, i) => ({ r, s: series[i], i })).filter((e) => e.s && e.s.x.length);
    const lines = present.map(({ r, i }) => ({ label: labels.get(r.id) ?? `#${r.id}`, color: colorAt(i) }));
    const data = align(present.map(({ s }) => ({ x: s!.x, y: ema(s!.y, smooth) })));
    return { lines, data };
  }

  async function loadTables(): Promise<void> {
    const targets: [HTMLElement, "audio" | "visual" | undefined, string][] = [
      [resultsBox, undefined, "No evaluated runs among these yet (results come from each run's latest evaluation)."],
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
          const table = await api.table(runIds(), v.split, blank);
          if (disposed) return;
          clear(box);
          // The results table is always drawn (its id is a stable hook); empty probes say so.
          if (!blank || table.rows.length) box.append(resultsTable(table, blank ? `probe-${blank}` : "results", none));
          else box.append(empty(none));
          if (!blank) renderPaired(table);
        } catch (err) {
          if (disposed) return;
          clear(box);
          box.append(errorBox(err, () => void loadTables()));
        }
      }),
    );
  }

  // Paired comparison: the groups are the results table's cells (a method on heard or unheard).
  const paired = { a: "", b: "", metric: "spl", margin: 2 };
  let pairedSeq = 0;

  function renderPaired(table: ResultsTable): void {
    clear(pairedBox);
    const options: { key: string; label: string; runs: number[] }[] = [];
    for (const row of table.rows) {
      for (const sounds of ["heard", "unheard"] as const) {
        const cell = row.cells[sounds];
        if (cell) options.push({ key: `${row.label}|${sounds}`, label: `${row.label}, ${sounds} (${cell.n} run${cell.n === 1 ? "" : "s"})`, runs: cell.runs });
      }
    }
    if (options.length < 2) {
      pairedBox.append(empty(`A comparison needs two groups of runs evaluated on ${table.split}; these runs make ${options.length}.`));
      return;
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
        void loadPaired();
      });
      return el;
    };
    const metric = h("select", { id: "paired-metric", "aria-label": "metric" }, ...["spl", "sr", "sna"].map((m) => h("option", { value: m, selected: m === paired.metric }, m.toUpperCase())));
    metric.addEventListener("change", () => {
      paired.metric = metric.value;
      void loadPaired();
    });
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
        if (disposed || seq !== pairedSeq) return;
        clear(result);
        const verdict = c.significant ? "verdict-significant" : c.equivalent ? "verdict-equivalent" : "verdict-open";
        const poi = c.probability_of_improvement;
        result.append(
          h("p", { id: "paired-verdict", class: `paired-verdict ${verdict}` }, c.sentence + "."),
          forestPlot(c),
          h(
            "div",
            { class: "field-hint" },
            `n = ${c.n_a} vs ${c.n_b} runs, ${c.episodes} shared ${c.split} episodes per run, ${c.draws.join("/")} draw(s); ` +
              `equivalence p = ${c.p_equivalence.toPrecision(2)}; P(A > B) = ${poi.mean.toFixed(2)} [${poi.low.toFixed(2)}, ${poi.high.toFixed(2)}] over runs. ` +
              `Checkpoints: ${Object.entries(c.checkpoints).map(([r, u]) => `#${r} @ ${u}`).join(", ")}.`,
          ),
        );
      } catch (err) {
        if (disposed || seq !== pairedSeq) return;
        clear(result);
        result.append(errorBox(err, () => void loadPaired()));
      }
    }
    void loadPaired();
  }

  function renderExports(): void {
    if (!runs.length) return;
    const ids = runIds().join(",");
    const fig = (name: "curves" | "betas", fmt: string) =>
      // What the chart shows is what the export draws: the same key, axis, band and smoothing.
      exportLink(
        name,
        fmt,
        urls.figure(name, fmt, { runs: ids, ...(name === "curves" ? { keys: v.key } : {}), axis: v.axis, band: v.band, smooth: v.smooth || undefined }),
      );
    const tab = (name: "results" | "probe-audio" | "probe-visual", fmt: string, text: string) =>
      exportLink(name, fmt, urls.table(name, fmt, { runs: ids, split: v.split }), text);
    clear(figureExports);
    figureExports.append(
      h("span", { class: "exports-label" }, "Export figure:"),
      h("span", { class: "muted" }, `curves (${v.key || "—"})`),
      ...["pdf", "svg", "png", "csv"].map((f) => fig("curves", f)),
      h("span", { class: "muted" }, "β weights"),
      ...["pdf", "svg", "png", "csv"].map((f) => fig("betas", f)),
    );
    clear(tableExports);
    tableExports.append(
      h("span", { class: "exports-label" }, "Export table:"),
      tab("results", "tex", "LaTeX"),
      tab("results", "csv", "CSV"),
      tab("results", "json", "JSON"),
      h("span", { class: "muted" }, "probes"),
      tab("probe-audio", "tex", "audio LaTeX"),
      tab("probe-audio", "csv", "audio CSV"),
      tab("probe-visual", "tex", "visual LaTeX"),
      tab("probe-visual", "csv", "visual CSV"),
    );
  }

  start().catch((err) => {
    if (disposed) return;
    clear(chartBox);
    chartBox.append(errorBox(err, () => location.reload()));
  });

  return () => {
    disposed = true;
    setChart(null);
  };
}

function clampSmooth(x: number): number {
  return Number.isFinite(x) ? Math.min(0.99, Math.max(0, x)) : 0;
}

/** Mean lines and their bands per group: three columns each (mean, lower, upper). */
export function groupedData(curves: Curves, smooth: number): { lines: LineDef[]; data: ChartData; bands: { upper: number; lower: number; color: string }[] } {
  const lines: LineDef[] = [];
  const bands: { upper: number; lower: number; color: string }[] = [];
  const columns: { x: number[]; y: (number | null)[] }[] = [];
  curves.groups.forEach((g, i) => {
    const color = colorAt(i);
    const base = lines.length;
    const maxN = Math.max(0, ...g.n);
    lines.push(
      { label: `${g.label} (n=${maxN})`, color, width: 2 },
      { label: `${g.label} lower`, color: "transparent", width: 1, legend: false },
      { label: `${g.label} upper`, color: "transparent", width: 1, legend: false },
    );
    bands.push({ upper: base + 2, lower: base + 1, color: withAlpha(color, 0.15) });
    columns.push({ x: g.x, y: ema(g.mean, smooth) }, { x: g.x, y: ema(g.lower, smooth) }, { x: g.x, y: ema(g.upper, smooth) });
  });
  return { lines, data: align(columns), bands };
}

function cellText(cell: TableCell | undefined, metric: "spl" | "success" | "sna"): HTMLElement {
  if (!cell) return h("td", { class: "num muted" }, "—");
  const mean = cell[metric];
  const ci = cell[`${metric}_ci95` as const];
  const title =
    `${cell.n} run${cell.n === 1 ? "" : "s"}, ${cell.episodes.join("/")} episodes, ${cell.draws.join("/")} draw(s), ` +
    `checkpoints ${cell.checkpoints.join(", ")}; interval over ${cell.over}`;
  return h(
    "td",
    { class: cell.n === 1 ? "num one-seed" : "num", title },
    `${mean.toFixed(1)} ± ${Number.isFinite(ci) ? ci.toFixed(1) : "—"}`,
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
