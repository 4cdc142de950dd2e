// The run page's System panel: the `system/*` series its training process sampled (CPU, memory,
// threads, load, disk free, the simulator's share of the step, each GPU through NVML), one
// chart per key the run logged, kept live by the run stream, and the machine it trained on.
// The keys and what they mean: GET /api/metrics (trainer/tracking.py SYSTEM_METRICS).
import { api } from "./api";
import { Chart, colorAt, frameThrottle, withAlpha } from "./charts";
import { append, h } from "./dom";
import { emptySeries, fromResponse, mergePoints, pointsByKey, type SeriesData } from "./series";
import type { LivePoint, MetricCatalog, RunDetail } from "./types";
import type { Panel } from "./panel";

export const SYSTEM_PREFIX = "system/";

/** The order the charts come in: the process, the machine, the disks, then each GPU's. */
const ORDER = ["cpu_percent", "rss_mb", "threads", "sim_wait_share", "load_1m", "disk_free_gb", "spectra_disk_free_gb"];

const GPU_ORDER = ["util", "mem_mb", "temp_c"];

/** Short titles with units (the catalog's description is each chart's tooltip). */
const TITLES: Record<string, string> = {
  cpu_percent: "CPU (% of one core)",
  rss_mb: "memory, RSS (MiB)",
  threads: "threads",
  sim_wait_share: "share of the step in the simulator",
  load_1m: "machine load (1 min)",
  disk_free_gb: "disk free: runs folder (GiB)",
  spectra_disk_free_gb: "disk free: spectrogram store (GiB)",
  util: "utilisation (%)",
  mem_mb: "memory used (MiB)",
  temp_c: "temperature (°C)",
};

/** "system/gpu1/temp_c" -> "GPU 1 temperature (°C)"; "system/rss_mb" -> "memory, RSS (MiB)". */
export function systemTitle(key: string): string {
  const rest = key.slice(SYSTEM_PREFIX.length);
  const gpu = /^gpu(\d+)\/(.+)$/.exec(rest);
  if (gpu) return `GPU ${gpu[1]} ${TITLES[gpu[2]] ?? gpu[2]}`;
  return TITLES[rest] ?? rest;
}

/** The run's system keys in the panel's order (unknown ones last, by name). */
export function systemKeys(logged: readonly string[]): string[] {
  // [group, index in it]: the ORDER keys, then GPU 0's util, memory, temperature, GPU 1's, ...
  const rank = (k: string): [number, number] => {
    const rest = k.slice(SYSTEM_PREFIX.length);
    const gpu = /^gpu(\d+)\/(.+)$/.exec(rest);
    if (gpu) return [1 + Number(gpu[1]), GPU_ORDER.indexOf(gpu[2]) >>> 0];
    const i = ORDER.indexOf(rest);
    return i >= 0 ? [0, i] : [Infinity, 0];
  };
  const cmp = (a: string, b: string) => {
    const [ra, rb] = [rank(a), rank(b)];
    return ra[0] - rb[0] || ra[1] - rb[1] || a.localeCompare(b);
  };
  return logged.filter((k) => k.startsWith(SYSTEM_PREFIX)).sort(cmp);
}

/** The flags that decide how fast a run trains here (bf16 matmuls: docs/BENCHMARKS.md). */
const KEY_FLAGS = ["avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"];

/** One line about the machine: "AMD EPYC (family 26, model 2) · 2 cores · 7.7 GiB · avx2 …". */
export function machineText(machine: Record<string, unknown>): string {
  const model = String(machine.cpu_model ?? "unknown CPU");
  const family = machine.cpu_family != null ? `family ${machine.cpu_family}, model ${machine.cpu_model_number}` : null;
  const flags = Array.isArray(machine.cpu_flags) ? (machine.cpu_flags as string[]) : [];
  const parts = [
    family ? `${model} (${family})` : model,
    machine.cores != null ? `${machine.cores} cores` : null,
    machine.memory_gb != null ? `${machine.memory_gb} GiB` : null,
    machine.host ? `on ${machine.host}` : null,
    KEY_FLAGS.filter((f) => flags.includes(f)).join(" ") || null,
  ];
  return parts.filter(Boolean).join(" · ");
}

export interface SystemPanel extends Panel {
  addPoints(points: LivePoint[]): void;
}

export function systemPanel(run: RunDetail, el: HTMLElement, catalog: MetricCatalog, onFound: () => void): SystemPanel {
  const about = new Map(catalog.metrics.map((m) => [m.key, m.description]));
  const series = new Map<string, SeriesData>();
  const charts = new Map<string, Chart>();
  const dirty = new Set<string>();
  const grid = h("div", { class: "chart-grid system-grid" });
  const note = h("div", { class: "state state-empty", id: "no-system" }, "No system metrics yet: the training process samples them every few seconds while it trains.");
  const machine = run.machine as Record<string, unknown> | null | undefined;
  const flags = machine && Array.isArray(machine.cpu_flags) ? (machine.cpu_flags as string[]) : [];
  append(el, [
    machine
      ? h(
          "div",
          { class: "run-machine", id: "run-machine" },
          h("strong", {}, "Machine: "),
          machineText(machine),
          flags.length ? h("details", { class: "cpu-flags" }, h("summary", {}, `all ${flags.length} CPU flags`), h("code", {}, flags.join(" "))) : null,
        )
      : null,
    note,
    grid,
  ]);
  if (machine) onFound();

  function addChart(key: string): void {
    const color = colorAt(charts.size % 10);
    const card = h("div", { class: "chart-card", id: `chart-${key.replaceAll("/", "-")}`, "data-key": key, title: about.get(key) ?? "" });
    grid.append(card);
    charts.set(
      key,
      new Chart(card, {
        title: systemTitle(key),
        xLabel: "update",
        height: 170,
        tools: false,
        lines: [
          { label: "value", color },
          { label: "min", color: "transparent", width: 1, legend: false },
          { label: "max", color: "transparent", width: 1, legend: false },
        ],
        bands: [{ upper: 2, lower: 1, color: withAlpha(color, 0.18) }],
      }),
    );
  }

  const draw = frameThrottle(() => {
    for (const key of dirty) {
      const s = series.get(key);
      const chart = charts.get(key);
      if (!s || !chart) continue;
      chart.setData([s.x, s.y, s.yMin, s.yMax]);
      chart.el.dataset.points = String(s.x.length);
      chart.el.dataset.last = s.y.length ? String(s.y[s.y.length - 1]) : "";
    }
    dirty.clear();
  });

  function show(keys: string[]): void {
    for (const key of keys) if (!charts.has(key)) addChart(key);
    note.hidden = charts.size > 0;
    if (charts.size) onFound();
  }

  void (async () => {
    try {
      const keys = systemKeys(await api.metricKeys(run.id));
      if (!keys.length) return;
      const metrics = await api.metrics(run.id, keys, "update", 1000);
      for (const s of metrics.series) {
        const fetched = fromResponse(s);
        const live = series.get(s.key); // points the stream brought meanwhile
        if (live) mergePoints(fetched, live.x.map((x, i) => ({ x, y: live.y[i] })));
        series.set(s.key, fetched);
        dirty.add(s.key);
      }
      show(keys);
      draw();
    } catch (err) {
      note.textContent = `cannot load the system metrics: ${(err as Error).message}`;
      onFound();
    }
  })();

  return {
    addPoints(points) {
      const fresh: string[] = [];
      for (const [key, pts] of pointsByKey(points)) {
        if (!key.startsWith(SYSTEM_PREFIX)) continue;
        if (!series.has(key)) {
          series.set(key, emptySeries());
          fresh.push(key);
        }
        if (mergePoints(series.get(key)!, pts)) dirty.add(key);
      }
      if (fresh.length) show(systemKeys([...charts.keys(), ...fresh]).filter((k) => !charts.has(k)));
      if (dirty.size) draw();
    },
    destroy() {
      for (const c of charts.values()) c.destroy();
    },
  };
}
