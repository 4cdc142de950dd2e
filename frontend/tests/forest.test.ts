import { describe, expect, it } from "vitest";
import { forestRange, forestRows, forestTicks } from "../src/forest";
import type { Comparison, Interval } from "../src/types";

const interval = (mean: number, half: number, over = "episodes"): Interval => ({ mean, low: mean - half, high: mean + half, half, n: 3, over });

function comparison(over: string, pairs: number): Comparison {
  return {
    metric: "spl", split: "test", blank: null, scope: "methods", margin: 2, n_a: 3, n_b: 3, episodes: 1000,
    difference: interval(2.1, 2.9, over), p: 0.14, p_permutation: null, permutation: null, p_mann_whitney: null, p_equivalence: 0.5, significant: false, equivalent: false,
    verdict: "", sentence: "", a: { label: "CRFN", runs: [1, 2, 3] }, b: { label: "AV-Nav", runs: [4, 5, 6] },
    a_runs: [], b_runs: [], pairs: Array.from({ length: pairs }, (_, i) => ({ seed: i, difference: interval(i - 5, 1), p: 0.5 })),
    draws: [3], checkpoints: {}, probability_of_improvement: interval(0.6, 0.2),
    sensitivity: { seed_sd: 4.0, detectable: 9.5, power: 0.8, alpha: 0.05 },
  };
}

describe("forest plot", () => {
  it("has a row per seed pair and the overall difference last", () => {
    const rows = forestRows(comparison("seeds", 3));
    expect(rows.map((r) => r.label)).toEqual(["seed 0 (episodes)", "seed 1 (episodes)", "seed 2 (episodes)", "A − B over 3 seeds"]);
    expect(rows[3].overall).toBe(true);
    expect(forestRows(comparison("episodes", 1)).at(-1)!.label).toBe("A − B (episodes, 1 seed)");
  });

  it("spans every interval, zero and both margins", () => {
    const [lo, hi] = forestRange(comparison("seeds", 3));
    expect(lo).toBeLessThan(-6); // seed 0: -5 - 1
    expect(hi).toBeGreaterThan(5); // overall: 2.1 + 2.9
    const [lo2, hi2] = forestRange({ ...comparison("seeds", 0), difference: interval(0.1, 0.2, "seeds") });
    expect(lo2).toBeLessThan(-2);
    expect(hi2).toBeGreaterThan(2);
  });

  it("labels round values across a wide axis and leaves out margins that would overlap them", () => {
    // Two seeds: an interval of ±46 points around +1.1, margin ±2 (the study's case).
    const ticks = forestTicks(-50, 52, 2, 370 / 102);
    expect(ticks.map((t) => t.label)).toEqual(["−40", "−20", "0", "+20", "+40"]);
    const px = ticks.map((t) => t.value * (370 / 102));
    for (let i = 1; i < px.length; i++) expect(px[i] - px[i - 1]).toBeGreaterThanOrEqual(30);
  });

  it("labels the margins where there is room, and only there", () => {
    expect(forestTicks(-6.5, 5.5, 2, 370 / 12).map((t) => t.label)).toEqual(["−6", "−4", "−2", "0", "+2", "+4"]);
    expect(forestTicks(-8, 8, 2.5, 370 / 16).map((t) => t.label)).toEqual(["−5", "−2.5", "0", "+2.5", "+5"]);
    // ±2.5 would sit 28 px from ±2 and ±3: left out (the shaded band still shows it).
    expect(forestTicks(-3.2, 3.4, 2.5, 370 / 6.6).map((t) => t.label)).toEqual(["−3", "−2", "−1", "0", "+1", "+2", "+3"]);
    // A margin on a tick is labelled once.
    expect(forestTicks(-4.5, 4.5, 2, 370 / 9).map((t) => t.label)).toEqual(["−4", "−2", "0", "+2", "+4"]);
  });
});
