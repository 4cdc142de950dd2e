// Metric series on the client: the server's (possibly downsampled) answer, then live points.
import type { Axis, LivePoint, Series } from "./types";

export interface SeriesData {
  x: number[];
  y: number[];
  /** Envelope of each point: a downsampled bucket's min and max, else y itself. */
  yMin: number[];
  yMax: number[];
  downsampled: boolean;
  /**
   * The last step the server's answer summarised. A downsampled bucket sits at the middle of
   * the steps it covers, so live points up to here are already inside the last bucket.
   */
  coveredUntil: number;
}

export function emptySeries(): SeriesData {
  return { x: [], y: [], yMin: [], yMax: [], downsampled: false, coveredUntil: -Infinity };
}

export function fromResponse(s: Series): SeriesData {
  const n = s.x.length;
  let coveredUntil = n ? s.x[n - 1] : -Infinity;
  if (s.downsampled && n > 1) {
    // Equal-width buckets: the last one reaches half a bucket past its centre.
    coveredUntil += (s.x[n - 1] - s.x[0]) / (n - 1) / 2;
  }
  return {
    x: s.x.slice(),
    y: s.y.slice(),
    yMin: s.y_min.length === n ? s.y_min.slice() : s.y.slice(),
    yMax: s.y_max.length === n ? s.y_max.slice() : s.y.slice(),
    downsampled: s.downsampled,
    coveredUntil,
  };
}

/** First index whose x is >= `x` (xs sorted ascending). */
export function lowerBound(xs: number[], x: number): number {
  let lo = 0;
  let hi = xs.length;
  while (lo < hi) {
    const mid = (lo + hi) >>> 1;
    if (xs[mid] < x) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

/**
 * Merges points (in the order the server sent them) into `series`, in place: kept sorted by x,
 * a point at an x already there replaces it (the latest value wins: a run resumed from a
 * checkpoint logs its updates again). Points inside the downsampled part are skipped, since
 * their bucket already counts them. Returns whether anything changed.
 */
export function mergePoints(series: SeriesData, points: { x: number; y: number }[]): boolean {
  let changed = false;
  for (const { x, y } of points) {
    if (!Number.isFinite(x)) continue;
    if (series.downsampled && x <= series.coveredUntil) continue;
    const n = series.x.length;
    if (n === 0 || x > series.x[n - 1]) {
      // The common case: live points arrive in order.
      series.x.push(x);
      series.y.push(y);
      series.yMin.push(y);
      series.yMax.push(y);
    } else {
      const i = lowerBound(series.x, x);
      if (series.x[i] === x) {
        series.y[i] = y;
        series.yMin[i] = y;
        series.yMax[i] = y;
      } else {
        series.x.splice(i, 0, x);
        series.y.splice(i, 0, y);
        series.yMin.splice(i, 0, y);
        series.yMax.splice(i, 0, y);
      }
    }
    changed = true;
  }
  return changed;
}

/** A run stream's `points` batch, split per key, as (x, y) along `axis`. */
export function pointsByKey(points: LivePoint[], axis: Axis = "update"): Map<string, { x: number; y: number }[]> {
  const out = new Map<string, { x: number; y: number }[]>();
  for (const p of points) {
    let list = out.get(p.key);
    if (!list) out.set(p.key, (list = []));
    list.push({ x: axis === "update" ? p.update : p.env_steps, y: p.value });
  }
  return out;
}

/**
 * Exponential moving average with TensorBoard's debiasing (the first points are not pulled
 * towards 0). `weight` in [0, 1): 0 returns the values unchanged. Gaps (null / NaN) stay gaps
 * and do not reset the average.
 *
 * With `x`, the average is taken by x, not by index, so unevenly spaced points (val checks
 * every 50 updates, then a resumed run's denser ones) decay by the distance between them: a
 * point `dx` after the previous one decays it by `weight ** (dx / step)`, `step` being the
 * median spacing of the finite points. On evenly spaced points both give the same numbers.
 * backend/export.py `ema` computes the same (the exports draw what the page shows).
 */
export function ema(values: readonly (number | null)[], weight: number, x?: readonly number[]): (number | null)[] {
  const w = Math.min(Math.max(weight, 0), 0.999);
  if (w === 0) return values.slice();
  const at = (i: number) => (x ? x[i] : i);
  const finite = (v: number | null | undefined): v is number => v !== null && v !== undefined && Number.isFinite(v);
  const step = medianSpacing(values.map((v, i) => (finite(v) ? at(i) : null)));
  const out: (number | null)[] = new Array(values.length);
  let last = 0;
  let norm = 0;
  let prev: number | null = null;
  for (let i = 0; i < values.length; i++) {
    const v = values[i];
    if (!finite(v)) {
      out[i] = null;
      continue;
    }
    const d = prev === null ? w : w ** ((at(i) - prev) / step);
    last = last * d + (1 - d) * v;
    norm = norm * d + (1 - d);
    prev = at(i);
    out[i] = last / norm;
  }
  return out;
}

/** The median positive distance between consecutive xs (nulls skipped); 1 when there is none. */
function medianSpacing(xs: readonly (number | null)[]): number {
  const gaps: number[] = [];
  let prev: number | null = null;
  for (const x of xs) {
    if (x === null) continue;
    if (prev !== null && x > prev) gaps.push(x - prev);
    prev = x;
  }
  if (!gaps.length) return 1;
  gaps.sort((a, b) => a - b);
  const mid = gaps.length >> 1;
  return gaps.length % 2 ? gaps[mid] : (gaps[mid - 1] + gaps[mid]) / 2;
}

/**
 * Puts several series on one shared x (the union of their xs, sorted), with null where a
 * series has no point: the table layout uPlot draws (x first, then one column per series).
 */
export function align(series: { x: readonly number[]; y: readonly (number | null)[] }[]): [number[], ...(number | null)[][]] {
  const xs = new Set<number>();
  for (const s of series) for (const x of s.x) xs.add(x);
  const x = [...xs].sort((a, b) => a - b);
  const index = new Map(x.map((v, i) => [v, i]));
  const columns = series.map((s) => {
    const col: (number | null)[] = new Array(x.length).fill(null);
    s.x.forEach((v, i) => {
      col[index.get(v)!] = s.y[i] ?? null;
    });
    return col;
  });
  return [x, ...columns];
}
