import { describe, expect, it } from "vitest";
import { groupConfig, groupRuns, runLabels } from "../src/grouping";

const base = { dataset: "tiny", sounds: "heard", visual: "depth", audio: true, fusion: "crfn", beta_init: 0.2, lr: 0.00025 };
// The method's name comes from the server (RunDetail.method); stand in for it here.
const method = (cfg: Record<string, unknown>) => (cfg.fusion === "concat" ? "AV-Nav (concat)" : `CRFN (β=${cfg.beta_init})`);
const run = (id: number, extra: Record<string, unknown> = {}) => {
  const config = { ...base, seed: 0, ...extra };
  return { id, seed: (extra.seed as number) ?? 0, config, method: method(config) };
};

describe("groupConfig", () => {
  it("drops the seed and the fields that change speed, not results", () => {
    const cfg = groupConfig({ ...base, seed: 3, torch_threads: 2, device: "cpu", eval_interval: 10, checkpoint_interval: 5 });
    expect(cfg).toEqual(Object.fromEntries(Object.entries(base).sort(([a], [b]) => a.localeCompare(b))));
  });
});

describe("groupRuns", () => {
  it("puts seeds of one config together, in order of first appearance", () => {
    const groups = groupRuns([
      run(1, { seed: 0 }),
      run(2, { fusion: "concat", seed: 0 }),
      run(3, { seed: 1, torch_threads: 4 }),
      run(4, { fusion: "concat", seed: 1 }),
    ]);
    expect(groups.map((g) => g.runIds)).toEqual([[1, 3], [2, 4]]);
    expect(groups.map((g) => g.label)).toEqual(["CRFN (β=0.2)", "AV-Nav (concat)"]);
  });

  it("names what tells apart groups that share a method label", () => {
    const groups = groupRuns([run(1, { lr: 0.001 }), run(2, { lr: 0.002 }), run(3, { fusion: "concat" })]);
    expect(groups.map((g) => g.label)).toEqual(["CRFN (β=0.2) (lr=0.001)", "CRFN (β=0.2) (lr=0.002)", "AV-Nav (concat)"]);
  });

  it("ignores extra fields on request (the results table ignores sounds)", () => {
    const groups = groupRuns([run(1, { sounds: "heard" }), run(2, { sounds: "unheard" })], ["sounds"]);
    expect(groups).toHaveLength(1);
    expect(groups[0].runIds).toEqual([1, 2]);
  });
});

describe("runLabels", () => {
  it("labels each run by its group and seed", () => {
    const labels = runLabels([run(1, { seed: 0 }), run(2, { seed: 1 })]);
    expect(labels.get(1)).toBe("CRFN (β=0.2) · seed 0 · #1");
    expect(labels.get(2)).toBe("CRFN (β=0.2) · seed 1 · #2");
  });

  it("gives a single run just its method", () => {
    expect(runLabels([run(7)]).get(7)).toBe("CRFN (β=0.2)");
  });
});
