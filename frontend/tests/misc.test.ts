import { describe, expect, it } from "vitest";
import { duration } from "../src/format";
import { orderGroups } from "../src/pages/launch";
import { compareHash, parseIds, parseRoute } from "../src/router";
import { parseValues } from "../src/schema-form";
import { rowsFromSeries, updateLabel } from "../src/val-panel";
import type { Preset, RunListItem } from "../src/types";

describe("routes", () => {
  it("parses every page", () => {
    expect(parseRoute("").page).toBe("runs");
    const runs = parseRoute("#/runs?status=running&tag=r%C3%A9seau");
    expect(runs.page === "runs" && runs.params.get("tag")).toBe("réseau");
    expect(parseRoute("#/launch")).toEqual({ page: "launch" });
    expect(parseRoute("#/run/42")).toEqual({ page: "run", id: 42 });
    expect(parseRoute("#/runs/42")).toEqual({ page: "run", id: 42 });
    expect(parseRoute("#/runs/x").page).toBe("notfound");
    const c = parseRoute("#/compare?runs=3,1,3,x");
    expect(c.page === "compare" && c.runs).toEqual([3, 1]);
    expect(parseRoute("#/nope").page).toBe("notfound");
    expect(parseIds("")).toEqual([]);
    expect(compareHash([1, 2])).toBe("#/compare?runs=1,2");
  });
});

describe("orderGroups", () => {
  it("puts the paper's groups first and keeps the server's order otherwise", () => {
    const p = (name: string, group: string): Preset => ({ name, group, label: name, config: {} });
    const groups = orderGroups([
      p("quick", "Quick (2-core CPU)"),
      p("b1", "beta_init 0.1/0.2/0.3 - Replica"),
      p("t1", "Table 1 - Replica depth, telephone"),
      p("nofc", "w/o fusion controller - Replica"),
      p("smoke", "Tests"),
      p("t2", "Table 1 - MP3D depth, telephone"),
    ]).map(([g, items]) => [g, items.map((i) => i.name)]);
    expect(groups).toEqual([
      ["Table 1 - Replica depth, telephone", ["t1"]],
      ["Table 1 - MP3D depth, telephone", ["t2"]],
      ["w/o fusion controller - Replica", ["nofc"]],
      ["beta_init 0.1/0.2/0.3 - Replica", ["b1"]],
      ["Quick (2-core CPU)", ["quick"]],
      ["Tests", ["smoke"]],
    ]);
  });
});

describe("parseValues", () => {
  it("types grid values like their field", () => {
    expect(parseValues("0.1, 0.2,,0.3", { type: "number" })).toEqual([0.1, 0.2, 0.3]);
    expect(parseValues("1, x", { type: "integer" })).toEqual([1, "x"]);
    expect(parseValues("true,false", { type: "boolean" })).toEqual([true, false]);
    expect(parseValues("crfn, concat", { type: "string", enum: ["concat", "crfn"] })).toEqual(["crfn", "concat"]);
  });
});

describe("tick labels", () => {
  it("use as many decimals as the spacing needs", async () => {
    const { tickLabels } = await import("../src/ticks");
    expect(tickLabels([0.19995, 0.2, 0.20005])).toEqual(["0.19995", "0.20000", "0.20005"]);
    expect(tickLabels([0, 0.25, 0.5])).toEqual(["0.00", "0.25", "0.50"]);
    expect(tickLabels([0, 20, 40])).toEqual(["0", "20", "40"]);
    expect(tickLabels([0, 2e6, 4e6])).toEqual(["0", "2M", "4M"]);
    expect(tickLabels([0, 250000, 500000])).toEqual(["0", "250k", "500k"]);
    expect(tickLabels([-1e-7, -5e-8, 0, 5e-8])).toEqual(["-1.0e-7", "-0.5e-7", "0", "0.5e-7"]);
    expect(tickLabels([1.3845, 1.385, 1.3855])).toEqual(["1.3845", "1.3850", "1.3855"]);
  });

  it("get an axis wide enough for the longest label, minus sign included", async () => {
    const { axisSize } = await import("../src/ticks");
    expect(axisSize(["0", "1"])).toBe(40);
    expect(axisSize(["-0.00270", "0.00270"])).toBe(24 + 8 * 8); // was a fixed 60: ")0.00270"
    expect(axisSize(null)).toBe(40);
  });

  it("write legend values with four significant digits, big ones grouped, tiny ones as powers", async () => {
    const { legendValue } = await import("../src/ticks");
    expect([0.19987654, 41.5517, -0.0027, 0, 409600, 2.7e-8].map(legendValue)).toEqual(["0.1999", "41.55", "-0.0027", "0", "409,600", "2.70e-8"]);
  });
});

describe("run page panels", () => {
  it("group keys by the part before their first slash", async () => {
    const { prefixOf } = await import("../src/run-charts");
    expect(["train/return", "ppo/approx_kl", "eval/val/spl", "loss"].map(prefixOf)).toEqual(["train", "ppo", "eval", "other"]);
  });
});

describe("durations", () => {
  it("read as hours and minutes", () => {
    expect(duration(3725)).toBe("1h 2m");
  });
});

describe("tags", () => {
  it("are split on commas, trimmed, de-duplicated, empties dropped", async () => {
    const { parseTags } = await import("../src/run-notes");
    expect(parseTags(" ablation, réseau ,, ablation ")).toEqual(["ablation", "réseau"]);
    expect(parseTags("")).toEqual([]);
  });
});

describe("the runs page's view in the URL", () => {
  it("round-trips filters, search, sort and page, leaving defaults out", async () => {
    const { runsHash, viewFromParams } = await import("../src/pages/runs");
    const view = viewFromParams(new URLSearchParams("status=running&tag=réseau&q=beta 0.2&sort=-best_val_spl&archived=1&offset=50"));
    expect(view).toMatchObject({ status: "running", tag: "réseau", q: "beta 0.2", sort: "-best_val_spl", archived: true, offset: 50, fusion: "" });
    const hash = runsHash(view);
    expect(viewFromParams(new URLSearchParams(hash.split("?")[1]))).toEqual(view);
    expect(runsHash(viewFromParams(new URLSearchParams("")))).toBe("#/runs");
    expect(viewFromParams(new URLSearchParams("offset=-3")).offset).toBe(0);
    expect(viewFromParams(new URLSearchParams("group=preset&cols=lr,seed"))).toMatchObject({ group: "preset", cols: ["lr", "seed"] });
    expect(viewFromParams(new URLSearchParams("group=colour")).group).toBe(""); // unknown: no groups
  });

  it("groups a page's runs by sweep or preset, in order of first appearance", async () => {
    const { grouped } = await import("../src/pages/runs");
    const run = (id: number, sweep_id: number | null, preset: string | null) => ({ id, sweep_id, preset }) as unknown as RunListItem;
    const runs = [run(5, 2, "smoke"), run(4, null, null), run(3, 2, "smoke"), run(2, 1, "tiny-crfn")];
    const ids = (gs: ReturnType<typeof grouped>) => gs.map((g) => [g.title, g.runs.map((r) => r.id)]);
    expect(ids(grouped(runs, ""))).toEqual([[null, [5, 4, 3, 2]]]);
    expect(ids(grouped(runs, "sweep"))).toEqual([["Sweep #2", [5, 3]], ["Not in a sweep", [4]], ["Sweep #1", [2]]]);
    expect(ids(grouped(runs, "preset"))).toEqual([["Preset smoke", [5, 3]], ["No preset (a config of its own)", [4]], ["Preset tiny-crfn", [2]]]);
  });
});

describe("val checks from a run's metrics", () => {
  const series = (key: string, x: number[], y: number[]) => ({ key, axis: "update" as const, count: x.length, downsampled: false, x, y, y_min: y, y_max: y });
  const metrics = (s: ReturnType<typeof series>[]) => ({ run_id: 1, axis: "update" as const, cursor: "0", last_point_id: 0, series: s });

  it("gives one row per val/spl update, in %, without intervals", () => {
    const rows = rowsFromSeries(
      metrics([series("val/spl", [100, 50], [0.25, 0.125]), series("val/sr", [50, 100], [0.5, 0.75]), series("val/sna", [100], [0.1])]),
    );
    expect(rows.map((r) => r.update)).toEqual([50, 100]);
    expect(rows.map((r) => [r.spl, r.success])).toEqual([
      [12.5, 50],
      [25, 75],
    ]);
    expect(rows[1].sna).toBeCloseTo(10);
    expect(Number.isNaN(rows[0].sna)).toBe(true); // not logged at update 50
    expect(Number.isNaN(rows[1].spl_low) && rows[1].episodes === null).toBe(true);
  });

  it("marks a row of episodes logged without a checkpoint, not a numbered one or a metric's", () => {
    expect(updateLabel({ update: 3, checkpoint: null })).toBe("3 (no checkpoint)");
    expect(updateLabel({ update: 3, checkpoint: 3 })).toBe("3");
    const [fromMetrics] = rowsFromSeries(metrics([series("val/spl", [100], [0.25])]));
    expect(updateLabel(fromMetrics)).toBe("100");
  });

  it("gives nothing for a run without val/spl", () => {
    expect(rowsFromSeries(metrics([series("val/spl", [], []), series("val/sr", [1], [0.5])]))).toEqual([]);
  });
});
