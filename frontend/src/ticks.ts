// Axis tick labels for the uPlot charts (kept apart from uPlot so they test without a DOM).

/**
 * Tick labels with as many decimals as the tick spacing needs (uPlot's default shows
 * "0.2 0.2 0.2" for β moving in the fourth decimal), k / M for frame counts, and powers of
 * ten for tiny values (PPO's policy loss is often ~1e-8).
 */
export function tickLabels(splits: number[]): string[] {
  const finite = splits.filter(Number.isFinite);
  const step = finite.length > 1 ? Math.abs(finite[1] - finite[0]) : Math.abs(finite[0] ?? 1) || 1;
  const big = Math.max(...finite.map(Math.abs), 0);
  const zero = (v: number) => Math.abs(v) < step / 1e6;
  if (big >= 1e4 && step >= 1) {
    const [div, unit] = big >= 1e6 ? [1e6, "M"] : [1e3, "k"];
    const decimals = Math.min(3, decimalsFor(step / div));
    return splits.map((v) => (Number.isFinite(v) ? (zero(v) ? "0" : `${(v / div).toFixed(decimals)}${unit}`) : ""));
  }
  if (big > 0 && big < 1e-3) {
    const e = Number(big.toExponential().split("e")[1]); // exact, unlike floor(log10)
    const decimals = Math.min(3, decimalsFor(step / 10 ** e));
    return splits.map((v) => (Number.isFinite(v) ? (zero(v) ? "0" : `${(v / 10 ** e).toFixed(decimals)}e${e}`) : ""));
  }
  const decimals = decimalsFor(step);
  return splits.map((v) => (Number.isFinite(v) ? (zero(v) ? 0 : v).toFixed(decimals) : ""));
}

/** The fewest decimals that write `step` (and so every tick, its multiples) exactly. */
export function decimalsFor(step: number): number {
  if (!(step > 0) || !Number.isFinite(step)) return 0;
  // Start where the step's leading digit is, then add digits until it is whole.
  let d = Math.max(0, -Math.floor(Math.log10(step)));
  while (d < 12 && Math.abs(step * 10 ** d - Math.round(step * 10 ** d)) > 1e-6 * step * 10 ** d) d++;
  return d;
}

/** Pixels for a y axis: room for its longest tick label (a minus sign included), none clipped. */
export function axisSize(values: string[] | null, min = 40): number {
  const longest = Math.max(0, ...(values ?? []).map((v) => v.length));
  return Math.max(min, 24 + 8 * longest); // tick, gap and ~8 px per glyph of the 12 px font
}

/**
 * A value as a chart's legend writes it: four significant digits ("0.1999", "41.55"),
 * thousands grouped for big ones ("409,600"), a power of ten for tiny ones ("2.70e-3").
 */
export function legendValue(v: number): string {
  if (!Number.isFinite(v)) return String(v);
  const a = Math.abs(v);
  if (a === 0) return "0";
  if (a < 1e-3) return v.toExponential(2);
  if (a >= 1e4) return Math.round(v).toLocaleString("en-US");
  return String(Number(v.toPrecision(4)));
}
