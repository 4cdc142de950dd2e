// The run page's curves: server series (downsampled, with their min/max band) kept live by
// the run stream's points.
import { api } from "./api";
import { BETA_A_COLOR, BETA_V_COLOR, Chart, colorAt, frameThrottle, withAlpha } from "./charts";
import { h } from "./dom";
import { align, emptySeries, fromResponse, mergePoints, pointsByKey, type SeriesData } from "./series";
import type { LivePoint } from "./types";

export const TRAIN_KEYS = [
  "train/return",
  "train/success",
  "train/spl",
  "train/sna",
  "loss/policy",
  "loss/value",
  "loss/entropy",
  "perf/fps",
] as const;
export const BETA_KEYS = ["fusion/beta_v", "fusion/beta_a"] as const;

export interface RunCharts {
  /** Fetches the series (once, before the stream is opened); resolves to the stream cursor. */
  load(): Promise<string>;
  /** The metric keys drawn (the stream is asked for these only). */
  keys: string[];
  addPoints(points: LivePoint[]): void;
  destroy(): void;
}

export function runCharts(runId: number, grid: HTMLElement, betasEl: HTMLElement, betaInit: number | null): RunCharts {
  const wantBetas = betaInit !== null;
  const keys: string[] = [...TRAIN_KEYS, ...(wantBetas ? BETA_KEYS : [])];
  const series = new Map<string, SeriesData>(keys.map((k) => [k, emptySeries()]));
  const charts = new Map<string, Chart>();
  const dirty = new Set<string>();

  TRAIN_KEYS.forEach((key, i) => {
    const el = h("div", { class: "chart-card", id: `chart-${key.replace("/", "-")}`, "data-key": key });
    grid.append(el);
    const color = colorAt(i % 10);
    charts.set(
      key,
      new Chart(el, {
        title: key,
        xLabel: "update",
        height: 190,
        lines: [
          { label: "value", color },
          { label: "min", color: "transparent", width: 1, legend: false },
          { label: "max", color: "transparent", width: 1, legend: false },
        ],
        bands: [{ upper: 2, lower: 1, color: withAlpha(color, 0.18) }],
      }),
    );
  });

  let betaChart: Chart | null = null;
  if (wantBetas) {
    betaChart = new Chart(betasEl, {
      title: "modality weights",
      xLabel: "update",
      height: 240,
      lines: [
        { label: "β_v (visual)", color: BETA_V_COLOR, width: 2 },
        { label: "β_a (audio)", color: BETA_A_COLOR, width: 2 },
        { label: `β init = ${betaInit}`, color: "#666", dash: [6, 5], width: 1.5 },
      ],
    });
  }

  const draw = frameThrottle(() => {
    for (const key of dirty) {
      const s = series.get(key)!;
      const chart = charts.get(key);
      if (chart) {
        chart.setData([s.x, s.y, s.yMin, s.yMax]);
        chart.setNote(s.x.length ? null : "no points yet");
        chart.el.classList.toggle("downsampled", s.downsampled);
        chart.el.dataset.points = String(s.x.length); // what is drawn, for tests and a11y tools
      }
    }
    if (betaChart && (dirty.has(BETA_KEYS[0]) || dirty.has(BETA_KEYS[1]))) {
      const v = series.get(BETA_KEYS[0])!;
      const a = series.get(BETA_KEYS[1])!;
      const [x, yv, ya] = align([v, a]);
      // The initial value as a dashed line across the whole run.
      betaChart.setData([x, yv, ya, x.map(() => betaInit)]);
      betasEl.dataset.points = String(x.length);
      betaChart.setNote(x.length ? null : "no points yet");
    }
    dirty.clear();
  });

  return {
    keys,
    async load() {
      try {
        const metrics = await api.metrics(runId, keys, "update", 2000);
        for (const s of metrics.series) series.set(s.key, fromResponse(s));
        for (const k of keys) dirty.add(k);
        draw();
        return metrics.cursor;
      } catch (err) {
        const text = `cannot load the series: ${(err as Error).message}`;
        for (const chart of charts.values()) chart.setNote(text);
        betaChart?.setNote(text);
        throw err;
      }
    },
    addPoints(points) {
      for (const [key, pts] of pointsByKey(points)) {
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
