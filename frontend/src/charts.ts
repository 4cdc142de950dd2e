// uPlot line charts: one class for every curve on the run and compare pages.
import uPlot from "uplot";
import { h } from "./dom";
import { axisSize, legendValue, tickLabels } from "./ticks";

export const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
// The same colours as the Rerun recording (trainer/rerun_sink.py), so both read alike.
export const BETA_V_COLOR = "rgb(230,120,20)";
export const BETA_A_COLOR = "rgb(40,110,220)";

export function colorAt(i: number): string {
  return PALETTE[i % PALETTE.length];
}

export function withAlpha(color: string, alpha: number): string {
  if (color.startsWith("#") && color.length === 7) {
    const [r, g, b] = [1, 3, 5].map((i) => parseInt(color.slice(i, i + 2), 16));
    return `rgba(${r},${g},${b},${alpha})`;
  }
  return color.replace(/^rgb\(([^)]+)\)$/, `rgba($1,${alpha})`);
}

// uPlot pads a flat series to [0, 100]; a small symmetric margin reads better (e.g. SR = 0).
function yRange(_u: uPlot, min: number, max: number): uPlot.Range.MinMax {
  if (min === null || max === null || !Number.isFinite(min) || !Number.isFinite(max)) return [0, 1];
  if (min === max) {
    const pad = Math.abs(min) * 0.1 || 0.5;
    return [min - pad, max + pad];
  }
  return uPlot.rangeNum(min, max, 0.1, true) as uPlot.Range.MinMax;
}

export interface LineDef {
  label: string;
  color: string;
  width?: number;
  dash?: number[];
  /** false: drawn (e.g. a band edge) but left out of the legend. */
  legend?: boolean;
}

export interface ChartOptions {
  title?: string;
  xLabel: string;
  height?: number;
  lines: LineDef[];
  /** Filled bands between two lines (indices into `lines`). */
  bands?: { upper: number; lower: number; color: string }[];
  /** false: the x axis may tick between whole numbers (default: whole steps, as updates are). */
  integerX?: boolean;
  /** false: no row of view tools (log scale, y range, full screen) under the plot. */
  tools?: boolean;
  /** The view changed: zoomed in x, or the tools' scale or range (see Chart.view). */
  onView?: () => void;
}

/** What a chart shows besides its data: an export of it draws the same. */
export interface ChartView {
  /** The x range it is zoomed to; null: all of the data. */
  x: [number, number] | null;
  yLog: boolean;
  yMin: number | null;
  yMax: number | null;
}

/** How the y axis is shown: the chart's tools change it. */
interface YView {
  log: boolean;
  min: number | null;
  max: number | null;
}

export type ChartData = [number[], ...(number | null)[][]];

// Whole-number steps for axes of whole numbers (PPO updates, frames): no "1.25" updates.
const INTEGER_INCRS = [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1e3, 2e3, 2.5e3, 5e3, 1e4, 2e4, 2.5e4, 5e4, 1e5, 2e5, 2.5e5, 5e5, 1e6, 2e6, 2.5e6, 5e6, 1e7, 2e7, 5e7, 1e8];


/** Points are drawn where a series has fewer than two values in view: a line needs two. */
function fewPoints(u: uPlot, seriesIdx: number, idx0: number, idx1: number): boolean {
  const ys = u.data[seriesIdx];
  let seen = 0;
  for (let i = idx0; i <= idx1 && seen < 2; i++) if (ys[i] != null) seen++;
  return seen < 2;
}

export class Chart {
  private plot: uPlot | null = null;
  private readonly holder: HTMLElement;
  private readonly noteEl: HTMLElement;
  private readonly observer: ResizeObserver | null;
  private data: ChartData;
  private readonly y: YView = { log: false, min: null, max: null };
  // The y axis only widens while a plot lives. uPlot lays a chart out again at most twice when
  // an axis changes size; tick labels whose length flips with the plot's height (PPO's policy
  // loss at ~1e-8: "-1.5e-8" / "-1.49e-8") would otherwise leave the axis wider than the room
  // laid out for it, sticking out of the chart's left edge.
  private yAxisWidth = 0;

  constructor(
    readonly el: HTMLElement,
    private readonly options: ChartOptions,
  ) {
    el.classList.add("chart");
    el.dataset.xLabel = options.xLabel; // uPlot draws it on the canvas: here for tests and readers
    this.holder = h("div", { class: "chart-plot" });
    this.noteEl = h("div", { class: "chart-note", hidden: true });
    el.append(this.holder, this.noteEl);
    if (options.tools !== false) el.append(this.tools());
    this.data = [[], ...options.lines.map(() => [])];
    // Resizing on the next frame, not inside the observer, avoids "ResizeObserver loop" errors.
    this.observer = typeof ResizeObserver === "undefined" ? null : new ResizeObserver(() => requestAnimationFrame(() => this.resize()));
    this.observer?.observe(el);
    this.build();
  }

  /** Shows a message over the chart (no data yet, an error); null hides it. */
  setNote(text: string | null): void {
    this.noteEl.hidden = text === null;
    this.noteEl.textContent = text ?? "";
  }

  setData(data: ChartData): void {
    this.data = data;
    if (!this.plot) return;
    this.plot.setData(this.shown());
    // uPlot redraws the legend only when the cursor moves: not hovering, it shows the latest.
    if (this.plot.cursor.idx == null) this.plot.setLegend({ idxs: this.data.map(() => null) }, false);
  }

  view(): ChartView {
    const xs = this.data[0];
    const scale = this.plot?.scales.x;
    const zoomed = scale?.min != null && scale.max != null && xs.length > 0 && (scale.min > xs[0] || scale.max < xs[xs.length - 1]);
    return { x: zoomed ? [scale!.min!, scale!.max!] : null, yLog: this.y.log, yMin: this.y.min, yMax: this.y.max };
  }

  /** The data as drawn: on a log scale, values <= 0 have no place (left as gaps). */
  private shown(): uPlot.AlignedData {
    if (!this.y.log) return this.data as uPlot.AlignedData;
    const [x, ...ys] = this.data;
    return [x, ...ys.map((col) => col.map((v) => (v !== null && v > 0 ? v : null)))] as uPlot.AlignedData;
  }

  /** The y scale in use (data-y-log, data-y-min, data-y-max), for tests and readers. */
  private mark(u: uPlot): void {
    const scale = u.scales.y;
    this.el.dataset.yLog = String(this.y.log);
    if (scale.min != null) this.el.dataset.yMin = String(scale.min);
    if (scale.max != null) this.el.dataset.yMax = String(scale.max);
  }

  /** Log scale, a fixed y range, full screen: the plot is rebuilt with the new y view. */
  private tools(): HTMLElement {
    const log = h("input", { type: "checkbox", class: "chart-log", "aria-label": "log scale" }) as HTMLInputElement;
    const bound = (cls: string, label: string) =>
      h("input", { type: "number", class: cls, step: "any", placeholder: "auto", "aria-label": label }) as HTMLInputElement;
    const lo = bound("chart-ymin", "y minimum");
    const hi = bound("chart-ymax", "y maximum");
    const full = h("button", { type: "button", class: "btn btn-small chart-full", title: "full screen (Esc leaves)" }, "⤢");
    const apply = () => {
      const num = (i: HTMLInputElement) => (i.value.trim() === "" || !Number.isFinite(Number(i.value)) ? null : Number(i.value));
      Object.assign(this.y, { log: log.checked, min: num(lo), max: num(hi) });
      this.rebuild();
      this.options.onView?.();
    };
    log.addEventListener("change", apply);
    lo.addEventListener("change", apply);
    hi.addEventListener("change", apply);
    full.addEventListener("click", () => this.fullScreen(!this.el.classList.contains("chart-fullscreen")));
    this.el.addEventListener("keydown", (e) => {
      if (e.key === "Escape") this.fullScreen(false);
    });
    return h(
      "div",
      { class: "chart-tools" },
      h("label", {}, log, " log"),
      h("label", {}, "y ", lo, "–", hi),
      full,
    );
  }

  private fullScreen(on: boolean): void {
    this.el.classList.toggle("chart-fullscreen", on);
    if (on) this.el.querySelector<HTMLElement>(".chart-full")?.focus();
    this.rebuild();
  }

  private height(): number {
    const base = this.options.height ?? 220;
    return this.el.classList.contains("chart-fullscreen") ? Math.max(base, window.innerHeight - 120) : base;
  }

  private rebuild(): void {
    this.plot?.destroy();
    this.build();
  }

  destroy(): void {
    this.observer?.disconnect();
    this.plot?.destroy();
    this.plot = null;
  }

  private width(): number {
    return Math.max(200, Math.floor(this.el.clientWidth || 480));
  }

  private resize(): void {
    if (!this.plot) return;
    const width = this.width();
    if (Math.abs(width - this.plot.width) > 1 || this.height() !== this.plot.height) this.plot.setSize({ width, height: this.height() });
  }

  private yScale(): uPlot.Scale {
    const { log, min, max } = this.y;
    const range = (u: uPlot, lo: number, hi: number): uPlot.Range.MinMax => {
      const auto = log ? uPlot.rangeLog(lo > 0 ? lo : 1e-3, hi > 0 ? hi : 1, 10, true) : yRange(u, lo, hi);
      // A log axis has no place for 0 or below: such a bound is left to the data.
      const fixed = (v: number | null) => (v !== null && (!log || v > 0) ? v : null);
      return [fixed(min) ?? auto[0], fixed(max) ?? auto[1]] as uPlot.Range.MinMax;
    };
    return log ? { distr: 3, log: 10, range } : { range };
  }

  /** The last value a series has (null: none yet). */
  private latest(seriesIdx: number): number | null {
    const col = this.data[seriesIdx] ?? [];
    for (let i = col.length - 1; i >= 0; i--) if (col[i] != null) return col[i] as number;
    return null;
  }

  /**
   * The legend's value of a series: the one under the cursor, else (not hovering) its latest,
   * so that the one legend of a chart always says something ("update: latest", not "--").
   */
  private legendText(seriesIdx: number, value: number | null, idx: number | null): string {
    if (idx == null) {
      if (seriesIdx === 0) return this.data[0].length ? "latest" : "none yet";
      const last = this.latest(seriesIdx);
      return last === null ? "none yet" : legendValue(last);
    }
    return value == null ? "–" : legendValue(value);
  }

  private build(): void {
    const { lines, bands = [], title, xLabel } = this.options;
    this.yAxisWidth = 0;
    const value = (_u: uPlot, v: number | null, si: number, idx: number | null) => this.legendText(si, v, idx);
    const opts: uPlot.Options = {
      title,
      width: this.width(),
      height: this.height(),
      scales: { x: { time: false }, y: this.yScale() },
      cursor: { drag: { x: true, y: false } },
      hooks: {
        setScale: [(u, key) => (key === "y" ? this.mark(u) : this.options.onView?.())],
      },
      legend: { live: true },
      axes: [
        {
          label: xLabel,
          stroke: "#555",
          grid: { stroke: "#eee" },
          ticks: { stroke: "#ddd" },
          size: 40,
          values: (_u, splits) => tickLabels(splits),
          incrs: this.options.integerX === false ? undefined : INTEGER_INCRS,
        },
        { stroke: "#555", grid: { stroke: "#eee" }, ticks: { stroke: "#ddd" }, size: (_u, values) => (this.yAxisWidth = Math.max(this.yAxisWidth, axisSize(values))), values: (_u, splits) => tickLabels(splits) },
      ],
      series: [
        { label: xLabel, value },
        ...lines.map((l) => ({
          label: l.label,
          value,
          stroke: l.color,
          width: l.width ?? 1.5,
          dash: l.dash,
          spanGaps: true,
          points: { show: fewPoints, size: 6 },
        })),
      ],
      bands: bands.map((b) => ({ series: [b.upper + 1, b.lower + 1] as [number, number], fill: b.color })),
    };
    this.plot = new uPlot(opts, this.shown(), this.holder);
    // uPlot has no per-series legend switch: hide the rows of band edges.
    const rows = this.plot.root.querySelectorAll<HTMLElement>(".u-legend .u-series");
    lines.forEach((l, i) => {
      if (l.legend === false && rows[i + 1]) rows[i + 1].style.display = "none";
    });
  }
}

/** Schedules `fn` once per animation frame however often it is asked for (live streams). */
export function frameThrottle(fn: () => void): () => void {
  let pending = false;
  return () => {
    if (pending) return;
    pending = true;
    const run = () => {
      pending = false;
      fn();
    };
    if (typeof requestAnimationFrame === "function" && document.visibilityState !== "hidden") requestAnimationFrame(run);
    else setTimeout(run, 250);
  };
}
