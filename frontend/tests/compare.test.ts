import { describe, expect, it } from "vitest";
import { comparableOf, configDiff, incomparable } from "../src/compare/groups";
import { viewFromParams, viewHash } from "../src/compare/view";
import type { RunDetail } from "../src/types";

describe("the compare page's groups and view (issue 43)", () => {
  const run = (config: Record<string, unknown>, sounds = "unheard") => ({ dataset: "replica-like", sounds, config }) as unknown as RunDetail;
  it("tells comparable groups apart from the rest, with the reason", () => {
    const a = comparableOf([run({ sim_version: 2 })]);
    expect(incomparable(a, comparableOf([run({ sim_version: 2 })]))).toBeNull();
    expect(incomparable(a, comparableOf([run({ sim_version: 2 }, "heard")]))).toBe("sounds heard vs unheard");
    expect(incomparable(a, comparableOf([run({})]))).toBe("simulator v1 vs v2");
  });
  it("lists the fields that differ, the method first, the seed never", () => {
    const a = [run({ fusion: "crfn", num_updates: 40, seed: 0 }), run({ fusion: "crfn", num_updates: 40, seed: 1 })];
    const b = [run({ fusion: "concat", num_updates: 5, seed: 0 })];
    expect(configDiff(a, b)).toEqual([
      { field: "fusion", a: "crfn", b: "concat" },
      { field: "num_updates", a: "40", b: "5" },
    ]);
    expect(configDiff(a, a)).toEqual([]);
  });
  it("keeps the paired choice in the URL and reads it back", () => {
    const v = viewFromParams(new URLSearchParams("a=CRFN (β=0.2)|unheard&b=AV-Nav (concat)|unheard&vs=x|unheard;y|unheard&metric=sr&margin=3"));
    expect([v.a, v.b, v.family, v.metric, v.margin]).toEqual(["CRFN (β=0.2)|unheard", "AV-Nav (concat)|unheard", ["x|unheard", "y|unheard"], "sr", 3]);
    const back = viewFromParams(new URLSearchParams(viewHash([1, 2], v).split("?")[1]));
    expect(back).toEqual(v);
    expect(viewFromParams(new URLSearchParams("margin=-1&metric=zzz"))).toMatchObject({ margin: 2, metric: "spl" });
  });
});
