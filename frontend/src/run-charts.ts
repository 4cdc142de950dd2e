// The run page's curves: server series (downsampled, with their min/max band) kept live by
// the run stream's points. A run trained here shows the panels of the saved layout; a run
// trained elsewhere shows every key it logged (and each new one as it comes).
import { api } from "./api";
import { BETA_A_COLOR, BETA_V_COLOR, Chart, colorAt, frameThrottle, withAlpha } from "./charts";
import { h } from "./dom";
import { chunks, earliestCursor, externalPanels, xLabelFor, type Source } from "./external";
import { align, ema, emptySeries, fromResponse, mergePoints, pointsByKey, type SeriesData } from "./series";
import type { LivePoint, MetricCatalog, Metrics } from "./types";
import type { Panel } from "./panel";

export const BETA_KEYS = ["fusion/beta_v", "fusion/beta_a"] as const;

/** The run page's panels (metric keys), kept per browser: the same layout on every run. */
const LAYOUT_KEY = "avnav.run-panels";

/** The saved layout, else `defaults` (the server's first layout). */
export function savedPanels(defaults: readonly string[]): string[] {
  try {
    const keys: unknown = JSON.parse(localStorage.getItem(LAYOUT_KEY) ?? "null");
    if (Array.isArray(keys) && keys.every((k) => typeof k === "string")) return keys;
  } catch {
    // no storage (private mode) or not ours: the default layout
  }
  return [...defaults];
}

const SMOOTHING_KEY = "avnav.run-smoothing";

function savedSmoothing(): number {
  try {
    const w = Number(localStorage.getItem(SMOOTHING_KEY) ?? 0);
    return Number.isFinite(w) ? Math.min(0.99, Math.max(0, w)) : 0;
  } catch {
    return 0;
  }
}

function saveSmoothing(w: number): void {
  try {
    localStorage.setItem(SMOOTHING_KEY, String(w));
  } catch {
    // kept for this page only
  }
}

function savePanels(keys: string[]): void {
  try {
    localStorage.setItem(LAYOUT_KEY, JSON.stringify(keys));
  } catch {
    // the layout then lasts for this page only
  }
}

/** "loss/value" -> "loss": panels are grouped by the part of the key before its first slash. */
export function prefixOf(key: string): string {
  const i = key.indexOf("/");
  return i < 0 ? "other" : key.slice(0, i);
}

/** Keys a metrics request takes at once (backend/api/deps.py MAX_KEYS). */
const MAX_KEYS = 32;

export interface RunCharts extends Panel {
  /** Fetches the series (once, before the stream is opened); resolves to the stream cursor. */
  load(): Promise<string>;
  addPoints(points: LivePoint[]): void;
}

export interface RunChartsOptions {
  /** CRFN's beta_init: the beta plot's dashed line (null: none). */
  betaInit: number | null;
  /** The beta plot is drawn from the start (a run trained here that learns the weights). */
  betas: boolean;
  /** A run trained elsewhere: every key it logged is a panel, none saved as the layout; the
   * beta plot appears once it logged a weight (``onBetas``). */
  external?: {
    source: Source;
    /** config.x_axis: the x label of the keys it names. */
    xAxis: Map<string, string>;
    onBetas?: () => void;
  };
}

/** The panels of `panels` (grouped by prefix, each removable, more added from the run's logged
 * keys by `#add-panel`) and the beta chart; the layout is saved for every run page. A run
 * trained elsewhere instead charts each key it logged, in groups by prefix, without controls. */
export function runCharts(runId: number, grid: HTMLElement, betasEl: HTMLElement, options: RunChartsOptions, catalog: MetricCatalog): RunCharts {
  const about = new Map(catalog.metrics.map((m) => [m.key, m.description]));
  const catalogKeys = catalog.metrics.map((m) => m.key);
  const external = options.external ?? null;
  const betaInit = options.betaInit;
  let wantBetas = options.betas;
  const series = new Map<string, SeriesData>();
  const charts = new Map<string, Chart>();
  const dirty = new Set<string>();
  const isBeta = (k: string) => (BETA_KEYS as readonly string[]).includes(k);
  let panels = external ? [] : savedPanels(catalog.run_panels).filter((k) => !isBeta(k));
  let logged: string[] = [];
  let loaded = false;
  if (wantBetas) for (const k of BETA_KEYS) series.set(k, emptySeries());

  const adder = h("select", { id: "add-panel", "aria-label": "add a panel" }) as HTMLSelectElement;
  const reset = h("button", { class: "btn btn-small", type: "button" }, "Default panels");
  const groups = h("div", { class: "panel-groups" });
  // The smoothing of Compare's curves (the same debiased EMA by x), kept per browser.
  let smooth = savedSmoothing();
  const smoothOut = h("output", { for: "run-smoothing", class: "smooth-value" }, smooth.toFixed(2));
  const smoothIn = h("input", { id: "run-smoothing", type: "range", min: 0, max: 0.99, step: 0.01, value: String(smooth), "aria-label": "EMA smoothing" });
  smoothIn.addEventListener("input", () => {
    smooth = Math.min(0.99, Math.max(0, Number(smoothIn.value) || 0));
    smoothOut.textContent = smooth.toFixed(2);
    saveSmoothing(smooth);
    for (const k of charts.keys()) dirty.add(k);
    for (const k of BETA_KEYS) dirty.add(k);
    draw();
  });
  const smoothing = h("label", { class: "smooth", title: "the line smoothed; the shaded band stays the raw values' range" }, "EMA smoothing ", smoothIn, smoothOut);
  const controls = h("div", { class: "panel-controls" }, external ? null : adder, external ? null : reset, smoothing);
  grid.append(controls, groups);

  function groupGrid(prefix: string): HTMLElement {
    let group = groups.querySelector<HTMLElement>(`details[data-prefix="${CSS.escape(prefix)}"]`);
    if (!group) {
      group = h("details", { class: "panel-group", "data-prefix": prefix, open: true }, h("summary", {}, prefix), h("div", { class: "chart-grid" }));
      groups.append(group);
    }
    return group.querySelector<HTMLElement>(".chart-grid")!;
  }

  function addChart(key: string): void {
    const color = colorAt(Math.max(0, panels.indexOf(key)) % 10);
    const remove = external
      ? null
      : h("button", { class: "panel-remove", type: "button", title: `remove the ${key} panel`, "aria-label": `remove ${key}` }, "×");
    const el = h("div", { class: "chart-card", id: `chart-${key.replaceAll("/", "-")}`, "data-key": key, title: about.get(key) ?? "" }, remove);
    remove?.addEventListener("click", () => removePanel(key));
    groupGrid(prefixOf(key)).append(el);
    series.set(key, series.get(key) ?? emptySeries());
    const ownX = external?.xAxis.get(key);
    charts.set(
      key,
      new Chart(el, {
        title: key,
        xLabel: external ? xLabelFor(key, external.source, external.xAxis) : "update",
        height: 190,
        lines: [
          { label: "value", color },
          { label: "min", color: "transparent", width: 1, legend: false },
          { label: "max", color: "transparent", width: 1, legend: false },
        ],
        bands: [{ upper: 2, lower: 1, color: withAlpha(color, 0.18) }],
      }),
    );
    // An imported curve whose x is not the run's steps (a checkpoint index) says so.
    if (ownX) el.append(h("div", { class: "field-hint x-axis-note" }, `x: ${ownX}`));
    dirty.add(key);
  }

  function removePanel(key: string): void {
    charts.get(key)?.destroy();
    charts.delete(key);
    series.delete(key);
    const card = groups.querySelector(`[data-key="${CSS.escape(key)}"]`);
    const group = card?.closest("details");
    card?.remove();
    if (group && !group.querySelector(".chart-card")) group.remove();
    panels = panels.filter((k) => k !== key);
    savePanels(panels);
    fillAdder();
  }

  /** A panel for ``key`` (with ``live`` points the stream just brought), its series fetched. */
  async function addPanel(key: string, live: { x: number; y: number }[] = []): Promise<void> {
    if (charts.has(key)) return;
    panels = [...panels, key];
    if (!external) savePanels(panels);
    addChart(key);
    if (live.length) mergePoints(series.get(key)!, live);
    fillAdder();
    if (!loaded) return; // load() fetches every panel's series
    try {
      const metrics = await api.metrics(runId, [key], "update", 2000);
      const fetched = metrics.series.find((x) => x.key === key);
      const now = series.get(key);
      if (fetched && now) {
        const s = fromResponse(fetched);
        // Points the stream brought while the series was on its way.
        mergePoints(s, now.x.map((x, i) => ({ x, y: now.y[i] })));
        series.set(key, s);
      }
      dirty.add(key);
      draw();
    } catch (err) {
      charts.get(key)?.setNote(`cannot load the series: ${(err as Error).message}`);
    }
  }

  /** The keys the run has logged and no panel shows, by prefix. */
  function fillAdder(): void {
    adder.replaceChildren(h("option", { value: "" }, "+ add a panel…"));
    const free = logged.filter((k) => !charts.has(k) && !isBeta(k));
    for (const prefix of [...new Set(free.map(prefixOf))].sort()) {
      const og = h("optgroup", { label: prefix });
      for (const k of free.filter((x) => prefixOf(x) === prefix)) og.append(h("option", { value: k, title: about.get(k) ?? "" }, k));
      adder.append(og);
    }
    adder.disabled = free.length === 0;
  }
  adder.addEventListener("change", () => {
    const key = adder.value;
    adder.value = "";
    if (key) void addPanel(key);
  });
  reset.addEventListener("click", () => {
    for (const key of [...charts.keys()]) removePanel(key);
    for (const key of catalog.run_panels) void addPanel(key);
  });
  if (!external) {
    for (const key of panels) addChart(key);
    fillAdder();
    void api.metricKeys(runId).then(
      (keys) => {
        logged = keys;
        fillAdder();
      },
      () => undefined, // the panels shown still work; nothing to add from
    );
  }

  let betaChart: Chart | null = null;
  function makeBetaChart(): void {
    wantBetas = true;
    for (const k of BETA_KEYS) if (!series.has(k)) series.set(k, emptySeries());
    betaChart = new Chart(betasEl, {
      title: "modality weights",
      xLabel: external ? xLabelFor(BETA_KEYS[0], external.source, external.xAxis) : "update",
      height: 240,
      lines: [
        { label: "β_v (visual)", color: BETA_V_COLOR, width: 2 },
        { label: "β_a (audio)", color: BETA_A_COLOR, width: 2 },
        ...(betaInit !== null ? [{ label: `β init = ${betaInit}`, color: "#666", dash: [6, 5], width: 1.5 }] : []),
      ],
    });
    external?.onBetas?.();
  }
  if (wantBetas) makeBetaChart();

  const draw = frameThrottle(() => {
    for (const key of dirty) {
      const s = series.get(key);
      const chart = charts.get(key);
      if (chart && s) {
        chart.setData([s.x, ema(s.y, smooth, s.x), s.yMin, s.yMax]);
        chart.setNote(s.x.length ? null : "no points yet");
        chart.el.classList.toggle("downsampled", s.downsampled);
        chart.el.dataset.points = String(s.x.length); // what is drawn, for tests and a11y tools
        const smoothed = ema(s.y, smooth, s.x);
        chart.el.dataset.series = JSON.stringify({ x: s.x, y: smoothed }); // what is drawn, for tests
        const last = s.y.length ? s.y[s.y.length - 1] : null;
        chart.el.dataset.last = last === null ? "" : String(last);
      }
    }
    if (betaChart && (dirty.has(BETA_KEYS[0]) || dirty.has(BETA_KEYS[1]))) {
      const v = series.get(BETA_KEYS[0])!;
      const a = series.get(BETA_KEYS[1])!;
      const [x, yv, ya] = align([
        { x: v.x, y: ema(v.y, smooth, v.x) },
        { x: a.x, y: ema(a.y, smooth, a.x) },
      ]);
      // The initial value as a dashed line across the whole run.
      betaChart.setData(betaInit !== null ? [x, yv, ya, x.map(() => betaInit)] : [x, yv, ya]);
      betasEl.dataset.points = String(x.length);
      betaChart.setNote(x.length ? null : "no points yet");
    }
    dirty.clear();
  });

  /** The series of ``keys``, MAX_KEYS a request; the earliest cursor of the answers. */
  async function fetchSeries(keys: string[]): Promise<string> {
    const cursors: string[] = [];
    // No key to ask (a run that logged nothing yet): one request all the same, for the cursor.
    for (const part of keys.length ? chunks(keys, MAX_KEYS) : [[BETA_KEYS[0]]]) {
      const metrics: Metrics = await api.metrics(runId, part, "update", 2000);
      cursors.push(metrics.cursor);
      for (const s of metrics.series) if (series.has(s.key)) series.set(s.key, fromResponse(s));
    }
    return earliestCursor(cursors);
  }

  return {
    async load() {
      try {
        if (external) {
          // Every key the run logged, in groups by prefix (the catalog's first, in its order).
          logged = await api.metricKeys(runId);
          for (const key of externalPanels(logged, catalogKeys, BETA_KEYS)) void addPanel(key);
          if (!wantBetas && logged.some(isBeta)) makeBetaChart();
          if (!charts.size) grid.append(h("div", { class: "state state-empty", id: "no-curves" }, "This run has logged no curves yet."));
        }
        const keys = [...panels, ...(wantBetas ? BETA_KEYS : [])];
        const cursor = await fetchSeries(keys);
        for (const k of keys) dirty.add(k);
        loaded = true;
        draw();
        return cursor;
      } catch (err) {
        const text = `cannot load the series: ${(err as Error).message}`;
        for (const chart of charts.values()) chart.setNote(text);
        betaChart?.setNote(text);
        throw err;
      }
    },
    addPoints(points) {
      for (const [key, pts] of pointsByKey(points)) {
        if (external && !series.has(key)) {
          // A key the run had not logged when the page opened: its panel (or the beta plot) now.
          if (isBeta(key)) {
            makeBetaChart();
          } else {
            grid.querySelector("#no-curves")?.remove();
            logged = [...logged, key];
            void addPanel(key, pts);
            continue;
          }
        }
        const s = series.get(key);
        if (s && mergePoints(s, pts)) dirty.add(key); // keys we do not chart are dropped
      }
      if (dirty.size) draw();
    },
    destroy() {
      for (const c of charts.values()) c.destroy();
      betaChart?.destroy();
    },
  };
}
