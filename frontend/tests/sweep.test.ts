import { describe, expect, it } from "vitest";
import { parseRoute, sweepHash } from "../src/router";
import { RANGE, shortLabel, valueText, yDomain } from "../src/sweep-chart";

describe("sweep routes", () => {
  it("reads the list, a sweep and its metric", () => {
    expect(parseRoute("#/sweeps")).toEqual({ page: "sweeps" });
    const r = parseRoute("#/sweeps/12?metric=val_spl");
    expect(r.page === "sweep" && r.id === 12 && r.params.get("metric") === "val_spl").toBe(true);
    expect(parseRoute("#/sweeps/x").page).toBe("notfound");
    expect(sweepHash(3)).toBe("#/sweeps/3");
    expect(sweepHash(3, "test_spl")).toBe("#/sweeps/3");
    expect(sweepHash(3, "val_sr")).toBe("#/sweeps/3?metric=val_sr");
  });
});

describe("sweep chart", () => {
  it("writes grid values as the axis shows them", () => {
    expect(valueText(0.1)).toBe("0.1");
    expect(valueText(null)).toBe("null");
    expect(valueText("crfn")).toBe("crfn");
    expect(valueText([1, 2])).toBe("[1,2]");
    expect(shortLabel("test SPL (best val checkpoint)")).toBe("test SPL");
  });

  it("spans the points and the intervals cut at 0-100 %", () => {
    const v = (points: number[], low: number | null, high: number | null) => ({
      value: 0,
      points: points.map((m, i) => ({ run: i, seed: i, metric: m })),
      n: points.length,
      mean: points.length ? points.reduce((a, b) => a + b) / points.length : null,
      low,
      high,
      half: null,
    });
    const [lo, hi] = yDomain([v([40, 50], -18.5, 108.5), v([60, 70], 1.5, 128.5)]);
    expect(lo).toBe(RANGE[0]);
    expect(hi).toBe(RANGE[1]);
    const [a, b] = yDomain([v([40, 50], 38, 52)]);
    expect(a).toBeGreaterThan(30);
    expect(a).toBeLessThan(38);
    expect(b).toBeGreaterThan(52);
    expect(yDomain([v([], null, null)])).toEqual(RANGE);
  });
});
