// @vitest-environment happy-dom
// Runs trained elsewhere (a client script, TensorBoard or SoundSpaces imports) on the dashboard.
import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import { ApiError } from "../src/api";
import { refusal, unmeasured } from "../src/compare/paired-panel";
import { chunks, compareXLabel, defaultXLabel, earliestCursor, externalPanels, isExternal, isSource, shortXLabel, sourceBadge, xAxisLabels, xLabelFor } from "../src/external";
import { meanPm, pct } from "../src/format";
import type { MetricCatalog, Metrics, TableCell } from "../src/types";

// The charts are uPlot canvases: here a stand-in that keeps what each was asked to draw.
const drawn = vi.hoisted(() => ({ charts: [] as { el: HTMLElement; options: { title?: string; xLabel: string; lines: unknown[] }; data: unknown[][]; note: string | null }[] }));
vi.mock("../src/charts", () => ({
  BETA_A_COLOR: "blue",
  BETA_V_COLOR: "orange",
  colorAt: () => "#000000",
  withAlpha: (c: string) => c,
  frameThrottle: (fn: () => void) => fn,
  Chart: class {
    data: unknown[][] = [];
    note: string | null = null;
    constructor(
      readonly el: HTMLElement,
      readonly options: { title?: string; xLabel: string; lines: unknown[] },
    ) {
      drawn.charts.push(this);
    }
    setData(data: unknown[][]) {
      this.data = data;
    }
    setNote(text: string | null) {
      this.note = text;
    }
    destroy() {}
  },
}));

const calls = vi.hoisted(() => ({ metrics: [] as string[][], keys: [] as string[] }));
vi.mock("../src/api", async (original) => {
  const real = await original<typeof import("../src/api")>();
  return {
    ...real,
    api: {
      metricKeys: async () => calls.keys,
      metrics: async (_id: number, keys: string[]): Promise<Metrics> => {
        calls.metrics.push(keys);
        const n = calls.metrics.length;
        return {
          run_id: 1,
          axis: "update",
          last_point_id: 10 * n,
          cursor: `${10 * n}.0.`,
          series: keys.map((key) => ({ key, axis: "update", count: 2, downsampled: false, x: [0, 10], y: [1, 2], y_min: [1, 2], y_max: [1, 2] })),
        };
      },
    },
  };
});

const catalog: MetricCatalog = {
  metrics: ["train/spl", "train/return", "loss/value", "val/spl", "fusion/beta_v", "fusion/beta_a"].map((key) => ({ key, description: `about ${key}` })),
  run_panels: ["train/return", "loss/value"],
  compare_keys: ["val/spl"],
};

beforeEach(() => {
  drawn.charts.length = 0;
  calls.metrics.length = 0;
  localStorage.clear();
});
afterEach(() => document.body.replaceChildren());

describe("sources", () => {
  it("tell runs trained elsewhere from the worker's, and name them", () => {
    expect(isExternal({ source: "worker" })).toBe(false);
    expect(isExternal({})).toBe(false); // an old answer without the field
    expect(["client", "tensorboard", "soundspaces"].every((s) => isExternal({ source: s as "client" }))).toBe(true);
    expect([isSource("soundspaces"), isSource("habitat"), isSource(null)]).toEqual([true, false, false]);
    const badge = sourceBadge("client");
    expect([badge.textContent, badge.dataset.source, badge.classList.contains("source-client")]).toEqual(["client", "client", true]);
  });

  it("say what the x of a curve is: updates here, steps or frames elsewhere, else config.x_axis", () => {
    expect(["worker", "client", "tensorboard", "soundspaces"].map((s) => defaultXLabel(s as "client"))).toEqual(["update", "step", "step", "frames"]);
    const xAxis = xAxisLabels({ x_axis: { "eval/spl": "checkpoint index", "bad": 3, "blank": " " } });
    expect([...xAxis]).toEqual([["eval/spl", "checkpoint index"]]);
    expect(xLabelFor("eval/spl", "soundspaces", xAxis)).toBe("checkpoint index");
    expect(xLabelFor("train/spl", "soundspaces", xAxis)).toBe("frames");
    expect(xAxisLabels({ x_axis: ["eval/spl"] }).size).toBe(0);
    // An axis label without its explanation (the chart's note says it whole).
    const long = new Map([["val/spl", "checkpoint index (the checkpoints do not say their step)"]]);
    expect(xLabelFor("val/spl", "soundspaces", long)).toBe("checkpoint index");
    expect(shortXLabel("a very long description of what this axis counts, really")).toBe("a very long description of what…");
    expect(shortXLabel("(only brackets)")).toBe("(only brackets)");
    expect(xAxisLabels(undefined).size).toBe(0);
  });

  it("label the compare chart's x as the runs do", () => {
    const ss = (x?: Record<string, string>) => ({ source: "soundspaces" as const, config: x ? { x_axis: x } : {} });
    expect(compareXLabel([ss({ "eval/spl": "checkpoint index" }), ss()], "eval/spl", "update")).toBe("checkpoint index");
    expect(compareXLabel([ss(), ss()], "train/spl", "update")).toBe("frames");
    expect(compareXLabel([ss(), { source: "client", config: {} }], "a", "update")).toBe("step");
    expect(compareXLabel([ss(), { source: "worker", config: {} }], "a", "env_steps")).toBe("frames");
    expect(compareXLabel([{ source: "worker", config: {} }], "a", "update")).toBe("update");
  });
});

describe("the panels of a run trained elsewhere", () => {
  it("chart every key it logged: the catalog's first, in its order, then the others by name", () => {
    expect(externalPanels(["my/loss", "val/spl", "train/spl", "fusion/beta_v", "acc", "my/acc"], catalog.metrics.map((m) => m.key), ["fusion/beta_v"])).toEqual([
      "train/spl",
      "val/spl",
      "acc",
      "my/acc",
      "my/loss",
    ]);
  });

  it("are fetched 32 keys a request, from the earliest cursor", () => {
    expect(chunks([1, 2, 3, 4, 5], 2)).toEqual([[1, 2], [3, 4], [5]]);
    expect(chunks([], 32)).toEqual([]);
    expect(earliestCursor(["12.3.", "9.7.running", "9.8."])).toBe("9.7.running");
    expect(earliestCursor([])).toBe("");
  });

  it("are drawn grouped by prefix, labelled by key, with their own x where config.x_axis says", async () => {
    const { runCharts } = await import("../src/run-charts");
    calls.keys = ["my/loss", "train/spl", "eval/ckpt_spl", "fusion/beta_v", ...Array.from({ length: 40 }, (_, i) => `many/k${String(i).padStart(2, "0")}`)];
    const grid = document.createElement("div");
    const betas = document.createElement("div");
    const onBetas = vi.fn();
    const charts = runCharts(7, grid, betas, { betaInit: null, betas: false, external: { source: "soundspaces", xAxis: new Map([["eval/ckpt_spl", "checkpoint index"]]), onBetas } }, catalog);
    document.body.append(grid, betas);
    const cursor = await charts.load();
    const panels = [...grid.querySelectorAll<HTMLElement>(".chart-card")].map((el) => el.dataset.key);
    expect(panels.slice(0, 3)).toEqual(["train/spl", "eval/ckpt_spl", "many/k00"]);
    expect(panels).toContain("my/loss");
    expect(panels).not.toContain("fusion/beta_v"); // the beta plot's
    expect(panels.length).toBe(43);
    // Groups by prefix; no layout controls (every key is shown), nothing saved as the layout;
    // the smoothing, as on every run page.
    const groups = [...grid.querySelectorAll<HTMLElement>(".panel-group")].map((g) => g.dataset.prefix);
    expect(groups).toEqual(["train", "eval", "many", "my"]);
    expect(grid.querySelector("#add-panel")).toBeNull();
    expect(grid.querySelector("#run-smoothing")).not.toBeNull();
    expect(grid.querySelector(".panel-remove")).toBeNull();
    expect(localStorage.getItem("avnav.run-panels")).toBeNull();
    // 43 panels and the two weights: two requests; the stream starts from the first's cursor.
    expect(calls.metrics.map((k) => k.length)).toEqual([32, 13]);
    expect(cursor).toBe("10.0.");
    const byTitle = new Map(drawn.charts.map((c) => [c.options.title, c]));
    expect(byTitle.get("eval/ckpt_spl")!.options.xLabel).toBe("checkpoint index");
    expect(grid.querySelector('[data-key="eval/ckpt_spl"] .x-axis-note')?.textContent).toBe("x: checkpoint index");
    expect(byTitle.get("my/loss")!.options.xLabel).toBe("frames");
    expect(grid.querySelector('[data-key="my/loss"] .x-axis-note')).toBeNull();
    expect(grid.querySelector<HTMLElement>('[data-key="train/spl"]')!.title).toBe("about train/spl");
    // It logged a weight: the beta plot is drawn (no beta_init line), and the page told.
    expect(onBetas).toHaveBeenCalledTimes(1);
    expect(byTitle.get("modality weights")!.options.lines.length).toBe(2);
    expect(grid.querySelector<HTMLElement>('[data-key="my/loss"]')!.dataset.points).toBe("2");
  });

  it("gain a panel for a key the run starts logging while the page is open", async () => {
    const { runCharts } = await import("../src/run-charts");
    calls.keys = ["my/loss"];
    const grid = document.createElement("div");
    const charts = runCharts(7, grid, document.createElement("div"), { betaInit: null, betas: false, external: { source: "client", xAxis: new Map() } }, catalog);
    await charts.load();
    charts.addPoints([
      { key: "my/loss", update: 20, env_steps: 20, value: 0.5 },
      { key: "my/new", update: 20, env_steps: 20, value: 3 },
    ]);
    expect(grid.querySelector<HTMLElement>('[data-key="my/loss"]')!.dataset.points).toBe("3");
    expect(grid.querySelector<HTMLElement>('[data-key="my/loss"]')!.dataset.last).toBe("0.5");
    expect(grid.querySelector('.panel-group[data-prefix="my"] [data-key="my/new"]')).not.toBeNull();
    await vi.waitFor(() => expect(calls.metrics.at(-1)).toEqual(["my/new"])); // its history
  });

  it("say so when there is nothing logged yet", async () => {
    const { runCharts } = await import("../src/run-charts");
    calls.keys = [];
    const grid = document.createElement("div");
    const charts = runCharts(7, grid, document.createElement("div"), { betaInit: null, betas: false, external: { source: "client", xAxis: new Map() } }, catalog);
    expect(await charts.load()).toBe("10.0."); // a cursor all the same
    expect(grid.querySelector("#no-curves")?.textContent).toContain("no curves yet");
    charts.addPoints([{ key: "first", update: 1, env_steps: 1, value: 1 }]);
    expect(grid.querySelector("#no-curves")).toBeNull();
    expect(grid.querySelector('.panel-group[data-prefix="other"] [data-key="first"]')).not.toBeNull();
  });

  it("leave a worker's run on the saved layout", async () => {
    const { runCharts } = await import("../src/run-charts");
    calls.keys = ["train/return", "loss/value", "my/loss"];
    const grid = document.createElement("div");
    const charts = runCharts(7, grid, document.createElement("div"), { betaInit: 1, betas: true }, catalog);
    await charts.load();
    expect([...grid.querySelectorAll<HTMLElement>(".chart-card")].map((el) => el.dataset.key)).toEqual(["train/return", "loss/value"]);
    expect(drawn.charts.find((c) => c.options.title === "train/return")!.options.xLabel).toBe("update");
    expect(drawn.charts.find((c) => c.options.title === "modality weights")!.options.lines.length).toBe(3);
    charts.addPoints([{ key: "my/loss", update: 1, env_steps: 1, value: 1 }]);
    expect(grid.querySelector('[data-key="my/loss"]')).toBeNull(); // not a panel: dropped
  });
});

describe("metrics a run did not measure", () => {
  it("read as a dash, never NaN or null", () => {
    expect(meanPm(null, null)).toBe("—");
    expect(meanPm(NaN, 1)).toBe("—");
    expect(meanPm(42.123, null)).toBe("42.1 ± —");
    expect(meanPm(42.123, 3.04)).toBe("42.1 ± 3.0");
    expect(pct(null)).toBe("—");
  });

  it("leave a distance not measured without its unit", async () => {
    const { metres } = await import("../src/episode-detail");
    expect([metres(null, 1), metres(3.21, 1)]).toEqual(["—", "3.2 m"]);
  });
});

describe("a comparison the API refuses", () => {
  it("shows the API's reason, with nothing to retry", () => {
    const box = refusal(new ApiError(409, "a and b share no test episode ids"))!;
    expect(box.id).toBe("paired-refusal");
    expect(box.textContent).toBe("Not comparable: a and b share no test episode ids");
    expect(box.querySelector("button")).toBeNull();
    expect(refusal(new ApiError(503, "down"))).toBeNull();
    expect(refusal(new Error("x"))).toBeNull();
  });

  it("is not asked for a metric a group did not measure", () => {
    const cell = (sna: number | null) => ({ spl: 40, success: 80, sna }) as TableCell;
    expect(unmeasured(cell(null))).toEqual(["sna"]);
    expect(unmeasured(cell(30))).toEqual([]);
  });
});

describe("the runs page's source filter", () => {
  it("round-trips in the URL, an unknown source dropped", async () => {
    const { runsHash, viewFromParams } = await import("../src/pages/runs");
    const view = viewFromParams(new URLSearchParams("source=soundspaces&status=finished"));
    expect(view.source).toBe("soundspaces");
    expect(runsHash(view)).toBe("#/runs?status=finished&source=soundspaces");
    expect(viewFromParams(new URLSearchParams("source=habitat")).source).toBe("");
  });
});

describe("the verdict's exports", () => {
  it("link the forest plot and the LaTeX table of exactly the comparison shown", async () => {
    const { pairedExports } = await import("../src/compare/paired-panel");
    const box = pairedExports([3, 7], [9], "sr", "val", 1.5);
    const links = [...box.querySelectorAll("a")].map((a) => a.getAttribute("href"));
    expect(links).toHaveLength(5);
    expect(links[0]).toBe("/api/export/figures/paired.pdf?a=3,7&b=9&metric=sr&split=val&margin=1.5");
    expect(links[4]).toBe("/api/export/tables/paired.tex?a=3,7&b=9&metric=sr&split=val&margin=1.5");
    expect(box.textContent).toContain("LaTeX");
  });
});
