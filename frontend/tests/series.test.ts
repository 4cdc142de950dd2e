import { describe, expect, it } from "vitest";
import { align, ema, emptySeries, fromResponse, lowerBound, mergePoints, pointsByKey } from "../src/series";
import type { Series } from "../src/types";

function response(partial: Partial<Series>): Series {
  const x = partial.x ?? [];
  const y = partial.y ?? [];
  return {
    key: "train/spl",
    axis: "update",
    count: x.length,
    downsampled: false,
    x,
    y,
    y_min: partial.y_min ?? y,
    y_max: partial.y_max ?? y,
    ...partial,
  };
}

describe("fromResponse", () => {
  it("copies the arrays and keeps the envelope", () => {
    const src = response({ x: [1, 2], y: [0.5, 0.6], y_min: [0.4, 0.5], y_max: [0.7, 0.8] });
    const s = fromResponse(src);
    expect(s).toMatchObject({ x: [1, 2], y: [0.5, 0.6], yMin: [0.4, 0.5], yMax: [0.7, 0.8], downsampled: false, coveredUntil: 2 });
    s.x.push(3);
    expect(src.x).toEqual([1, 2]);
  });

  it("extends the covered range by half a bucket when downsampled", () => {
    // Buckets of width 10 centred on 5, 15, 25: the last one covers up to 30.
    const s = fromResponse(response({ x: [5, 15, 25], y: [1, 2, 3], downsampled: true, count: 30 }));
    expect(s.coveredUntil).toBe(30);
  });
});

describe("mergePoints", () => {
  it("appends points after the end in order", () => {
    const s = fromResponse(response({ x: [1, 2], y: [10, 20] }));
    expect(mergePoints(s, [{ x: 3, y: 30 }, { x: 4, y: 40 }])).toBe(true);
    expect(s.x).toEqual([1, 2, 3, 4]);
    expect(s.y).toEqual([10, 20, 30, 40]);
    expect(s.yMin).toEqual([10, 20, 30, 40]);
    expect(s.yMax).toEqual([10, 20, 30, 40]);
  });

  it("replaces the value of an update seen before: the latest wins", () => {
    const s = fromResponse(response({ x: [1, 2, 3], y: [10, 20, 30] }));
    // A run resumed from the checkpoint at update 1 logs updates 2 and 3 again.
    mergePoints(s, [{ x: 2, y: 21 }, { x: 3, y: 31 }, { x: 2, y: 22 }]);
    expect(s.x).toEqual([1, 2, 3]);
    expect(s.y).toEqual([10, 22, 31]);
  });

  it("inserts out-of-order points sorted by x", () => {
    const s = emptySeries();
    mergePoints(s, [{ x: 5, y: 50 }, { x: 1, y: 10 }, { x: 3, y: 30 }, { x: 4, y: 40 }]);
    expect(s.x).toEqual([1, 3, 4, 5]);
    expect(s.y).toEqual([10, 30, 40, 50]);
  });

  it("keeps the min/max envelope of the buckets it does not touch", () => {
    const s = fromResponse(response({ x: [5, 15], y: [1, 2], y_min: [0, 1], y_max: [3, 4], downsampled: true }));
    mergePoints(s, [{ x: 25, y: 7 }]);
    expect(s.yMin).toEqual([0, 1, 7]);
    expect(s.yMax).toEqual([3, 4, 7]);
  });

  it("skips live points that the downsampled answer already summarised", () => {
    // Buckets centred on 5 and 15 (width 10) cover updates up to 20.
    const s = fromResponse(response({ x: [5, 15], y: [1, 2], downsampled: true }));
    expect(mergePoints(s, [{ x: 3, y: 100 }, { x: 18, y: 100 }, { x: 20, y: 100 }])).toBe(false);
    mergePoints(s, [{ x: 21, y: 3 }]);
    expect(s.x).toEqual([5, 15, 21]);
    expect(s.y).toEqual([1, 2, 3]);
  });

  it("reports no change for an empty batch and ignores non-finite x", () => {
    const s = emptySeries();
    expect(mergePoints(s, [])).toBe(false);
    expect(mergePoints(s, [{ x: Number.NaN, y: 1 }])).toBe(false);
    expect(s.x).toEqual([]);
  });
});

describe("lowerBound", () => {
  it("finds the first index at or after x", () => {
    expect(lowerBound([1, 3, 5], 0)).toBe(0);
    expect(lowerBound([1, 3, 5], 3)).toBe(1);
    expect(lowerBound([1, 3, 5], 4)).toBe(2);
    expect(lowerBound([1, 3, 5], 9)).toBe(3);
  });
});

describe("pointsByKey", () => {
  it("splits a batch by key along the chosen axis", () => {
    const batch = [
      { key: "a", update: 1, env_steps: 100, value: 0.1 },
      { key: "b", update: 1, env_steps: 100, value: 0.2 },
      { key: "a", update: 2, env_steps: 200, value: 0.3 },
    ];
    expect(pointsByKey(batch).get("a")).toEqual([{ x: 1, y: 0.1 }, { x: 2, y: 0.3 }]);
    expect(pointsByKey(batch, "env_steps").get("b")).toEqual([{ x: 100, y: 0.2 }]);
  });
});

describe("ema", () => {
  it("returns the values unchanged at weight 0", () => {
    expect(ema([1, 2, 3], 0)).toEqual([1, 2, 3]);
  });

  it("is debiased: a constant series stays constant", () => {
    for (const v of ema([5, 5, 5, 5], 0.9)) expect(v).toBeCloseTo(5, 10);
  });

  it("smooths with the TensorBoard formula", () => {
    const out = ema([0, 1], 0.5);
    // last = 0 -> 0 / (1 - 0.5) = 0; last = 0.5 -> 0.5 / (1 - 0.25) = 2/3.
    expect(out[0]).toBeCloseTo(0, 10);
    expect(out[1]).toBeCloseTo(2 / 3, 10);
  });

  it("keeps gaps as gaps without resetting the average", () => {
    const out = ema([2, null, 2, Number.NaN, 4], 0.5);
    expect(out[1]).toBeNull();
    expect(out[3]).toBeNull();
    expect(out[2]).toBeCloseTo(2, 10);
    // Third real value: last = 0.5*1.5 + 0.5*4 = 2.75; debias 1 - 0.125 -> 3.142857...
    expect(out[4]).toBeCloseTo(2.75 / 0.875, 10);
  });

  it("smooths by x: uneven points decay by their distance (tests/test_results.py has the same cases)", () => {
    // Median spacing 1.5: the second point decays the first by 0.5 ** (1 / 1.5), the third by 0.5 ** (2 / 1.5).
    const out = ema([0, 1, 1], 0.5, [0, 1, 3]);
    expect(out[1]).toBeCloseTo(0.5401880482872456, 12);
    expect(out[2]).toBeCloseTo(0.8571428571428571, 12);
    // Evenly spaced xs give the index EMA whatever the spacing.
    expect(ema([1, 3, 5, 7], 0.6, [0, 10, 20, 30])).toEqual(ema([1, 3, 5, 7], 0.6));
  });
});

describe("align", () => {
  it("puts series on the union of their xs with nulls where one has no point", () => {
    const [x, a, b] = align([
      { x: [1, 3], y: [10, 30] },
      { x: [2, 3, 4], y: [0.2, 0.3, 0.4] },
    ]);
    expect(x).toEqual([1, 2, 3, 4]);
    expect(a).toEqual([10, null, 30, null]);
    expect(b).toEqual([null, 0.2, 0.3, 0.4]);
  });
});
