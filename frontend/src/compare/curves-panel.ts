// The compare page's curves: one per run, or grouped over seeds by the server (mean and band),
// with their controls and the figure exports that draw exactly what the chart shows.
import { api, mapLimit, memoized, urls } from "../api";
import { Chart, colorAt, withAlpha, type ChartData, type LineDef } from "../charts";
import { clear, empty, errorBox, exportLink, h, loading } from "../dom";
import { compareXLabel, isExternal } from "../external";
import type { Panel } from "../panel";
import { align, ema } from "../series";
import type { Axis, Band, Curves, RunDetail, Series } from "../types";
import { clampSmooth, type CompareView, type Mode } from "./view";

const MAX_OVERLAY = 40; // per-run curves past this are unreadable: grouped mode is for many runs

export interface CurvesContext {
  runs: RunDetail[];
  labels: Map<number, string>;
  /** The metric keys any of the runs logged. */
  keys: string[];
  view: CompareView;
  /** The view changed (the page keeps it in the URL). */
  onView: () => void;
  isDisposed: () => boolean;
}

export function curvesPanel(box: HTMLElement, ctx: CurvesContext): Panel {
  const { runs, labels, keys, view: v } = ctx;
  let chart: Chart | null = null;
  let chartSignature = "";
  let curveSeq = 0;
  const cache = new Map<string, Promise<unknown>>();
  const cached = <T>(key: string, load: () => Promise<T>) => memoized(cache, key, load);
  const runIds = () => runs.map((r) => r.id);
  const disposed = () => ctx.isDisposed();

  const controls = h("div", { class: "toolbar compare-controls" });
  const chartBox = h("div", { id: "compare-chart", class: "chart-card compare-chart" });
  const caption = h("div", { id: "band-meaning", class: "field-hint" });
  const figureExports = h("div", { class: "exports" });
  box.append(controls, chartBox, caption, figureExports);

  function update(patch: Partial<CompareView>): void {
    Object.assign(v, patch);
    const band = controls.querySelector<HTMLSelectElement>("#compare-band");
    if (band) band.disabled = v.mode !== "groups";
    ctx.onView();
    renderExports();
    void loadCurves();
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

    // Runs trained elsewhere log at one step of their own (both axes are the same there): no
    // choice to offer when every run is such a run.
    const axisSel = h("select", { id: "compare-axis", "aria-label": "x axis", hidden: runs.every(isExternal) });
    axisSel.append(h("option", { value: "update" }, "x: update"), h("option", { value: "env_steps" }, "x: frames"));
    axisSel.value = v.axis;
    axisSel.addEventListener("change", () => update({ axis: axisSel.value as Axis }));

    const smoothOut = h("output", { for: "smoothing", class: "smooth-value" }, v.smooth.toFixed(2));
    const smooth = h("input", { id: "smoothing", type: "range", min: 0, max: 0.99, step: 0.01, value: String(v.smooth), "aria-label": "EMA smoothing" });
    smooth.addEventListener("input", () => {
      v.smooth = clampSmooth(Number(smooth.value));
      smoothOut.textContent = v.smooth.toFixed(2);
      ctx.onView();
      renderExports();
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

  async function loadCurves(): Promise<void> {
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
        if (disposed() || seq !== curveSeq) return;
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
        if (disposed() || seq !== curveSeq) return;
        ({ lines, data } = perRunData(shown, series, v.smooth));
        caption.textContent =
          (runs.length > MAX_OVERLAY ? `Showing the first ${MAX_OVERLAY} of ${runs.length} runs; grouped mode summarises all of them. ` : "") +
          (v.smooth ? `EMA smoothing ${v.smooth.toFixed(2)} (debiased).` : "Raw values (bucket means where a series is long).");
        if (data[0].length === 0) note = `no run has logged ${v.key}`;
      }
      const signature = JSON.stringify([v.mode, v.axis, v.key, lines.map((l) => l.label)]);
      if (!chart || signature !== chartSignature) {
        setChart(null);
        clear(chartBox);
        chart = new Chart(chartBox, { title: v.key, xLabel: compareXLabel(runs, v.key, v.axis), height: 360, lines, bands, onView: () => renderExports() });
        chartSignature = signature;
      }
      chart.setData(data);
      chart.setNote(note || null);
      // What is drawn, for tests and readers: the lines' labels and the smoothed columns.
      chartBox.dataset.points = String(data[0].length);
      chartBox.dataset.series = JSON.stringify({ x: data[0], lines: Object.fromEntries(lines.map((l, i) => [l.label, data[i + 1]])) });
    } catch (err) {
      if (disposed() || seq !== curveSeq) return;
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
    // Smoothed by x over each run's own points (val checks every eval_interval), as the
    // export smooths them (backend/export.py ema).
    const data = align(present.map(({ s }) => ({ x: s!.x, y: ema(s!.y, smooth, s!.x) })));
    return { lines, data };
  }

  function renderExports(): void {
    const ids = runIds().join(",");
    // What the chart shows is what the curves export draws: the same key, axis, band and
    // smoothing, one curve per run or seed groups, the x range zoomed to, the y range and scale.
    const shown = chart?.view();
    const curvesView = {
      key: [v.key], // any key: one with a comma or a space too
      mode: v.mode,
      x_min: shown?.x?.[0],
      x_max: shown?.x?.[1],
      y_min: shown?.yMin ?? undefined,
      y_max: shown?.yMax ?? undefined,
      y_log: shown?.yLog || undefined,
    };
    const fig = (name: "curves" | "betas", fmt: string) =>
      exportLink(
        name,
        fmt,
        urls.figure(name, fmt, { runs: ids, ...(name === "curves" ? curvesView : {}), axis: v.axis, band: v.band, smooth: v.smooth || undefined }),
      );
    clear(figureExports);
    figureExports.append(
      h("span", { class: "exports-label" }, "Export figure:"),
      h("span", { class: "muted" }, `curves (${v.key || "—"})`),
      ...["pdf", "svg", "png", "csv"].map((f) => fig("curves", f)),
    );
    // The β figure draws the runs whose fusion learns modality weights: none, no figure.
    if (runs.some((r) => r.learns_betas)) {
      figureExports.append(h("span", { class: "muted" }, "β weights"), ...["pdf", "svg", "png", "csv"].map((f) => fig("betas", f)));
    }
  }

  renderControls(keys);
  renderExports();
  void loadCurves();
  return { destroy: () => setChart(null) };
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
    // The group's steps are those its runs measured (GET /api/aggregate/curves, grid=measured):
    // smoothed by x over them, as the export does.
    columns.push({ x: g.x, y: ema(g.mean, smooth, g.x) }, { x: g.x, y: ema(g.lower, smooth, g.x) }, { x: g.x, y: ema(g.upper, smooth, g.x) });
  });
  return { lines, data: align(columns), bands };
}

