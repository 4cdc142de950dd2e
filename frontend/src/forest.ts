// A forest plot of a paired comparison: one row per same-seed pair (its interval over
// episodes) and the overall difference (its interval over seeds), with the zero line and the
// equivalence margin. Numbers come from GET /api/compare; nothing is computed here.
import { svg } from "./dom";
import { decimalsFor } from "./ticks";
import type { Comparison, Interval } from "./types";

const ROW = 22;
const LEFT = 190; // row labels
const RIGHT = 100; // interval text
const WIDTH = 660;
const TICK_GAP = 30; // px between two axis labels, so that "−2.0" and "0" never overlap

interface Row {
  label: string;
  interval: Interval;
  overall: boolean;
}

export function forestRows(c: Comparison): Row[] {
  const rows: Row[] = c.pairs.map((p) => ({ label: `seed ${p.seed} (episodes)`, interval: p.difference, overall: false }));
  const over = c.difference.over === "seeds" ? `over ${c.n_a === c.n_b ? c.n_a : `${c.n_a} vs ${c.n_b}`} seeds` : "(episodes, 1 seed)";
  rows.push({ label: `A − B ${over}`, interval: c.difference, overall: true });
  return rows;
}

/** The plot's x range: every interval, zero and both margins, padded by 5 %. */
export function forestRange(c: Comparison): [number, number] {
  const values = [0, -c.margin, c.margin];
  for (const r of forestRows(c)) values.push(r.interval.low, r.interval.high);
  const finite = values.filter(Number.isFinite);
  const lo = Math.min(...finite);
  const hi = Math.max(...finite);
  const pad = Math.max(0.5, 0.05 * (hi - lo));
  return [lo - pad, hi + pad];
}

export function forestPlot(c: Comparison): SVGSVGElement {
  const rows = forestRows(c);
  const height = (rows.length + 1) * ROW + 18;
  const [lo, hi] = forestRange(c);
  const x = (v: number) => LEFT + ((v - lo) / (hi - lo)) * (WIDTH - LEFT - RIGHT);
  const root = svg("svg", {
    id: "forest-plot",
    viewBox: `0 0 ${WIDTH} ${height}`,
    width: "100%",
    role: "img",
    "aria-label": `forest plot of ${c.a.label} minus ${c.b.label}`,
  });
  const bottom = rows.length * ROW + 8;
  // The equivalence band, then the zero line: what an interval inside or across means.
  root.appendChild(svg("rect", { class: "forest-margin", x: x(-c.margin), y: 4, width: x(c.margin) - x(-c.margin), height: bottom - 4 }));
  root.appendChild(svg("line", { class: "forest-zero", x1: x(0), x2: x(0), y1: 4, y2: bottom }));
  rows.forEach((r, i) => {
    const y = i * ROW + ROW / 2 + 6;
    const g = svg("g", { class: r.overall ? "forest-row overall" : "forest-row", "data-low": r.interval.low, "data-high": r.interval.high });
    const label = svg("text", { x: LEFT - 8, y: y + 4, "text-anchor": "end" });
    label.textContent = r.label;
    g.appendChild(label);
    if (Number.isFinite(r.interval.low) && Number.isFinite(r.interval.high)) {
      g.appendChild(svg("line", { class: "forest-ci", x1: x(r.interval.low), x2: x(r.interval.high), y1: y, y2: y }));
    }
    const size = r.overall ? 6 : 4;
    g.appendChild(
      r.overall
        ? svg("path", { class: "forest-point", d: `M${x(r.interval.mean)} ${y - size}l${size} ${size}l${-size} ${size}l${-size} ${-size}z` })
        : svg("rect", { class: "forest-point", x: x(r.interval.mean) - size / 2, y: y - size / 2, width: size, height: size }),
    );
    const value = svg("text", { x: WIDTH - RIGHT + 6, y: y + 4 });
    value.textContent = `${sign(r.interval.mean)} ± ${r.interval.half.toFixed(1)}`;
    g.appendChild(value);
    root.appendChild(g);
  });
  // Axis: round values across the range (zero among them), and the margins where there is room.
  for (const t of forestTicks(lo, hi, c.margin, (WIDTH - LEFT - RIGHT) / (hi - lo))) {
    const text = svg("text", { class: "forest-tick", x: x(t.value), y: bottom + 14, "text-anchor": "middle" });
    text.textContent = t.label;
    root.appendChild(text);
  }
  return root;
}

/**
 * The x axis's labels: multiples of a 1-2-5 step, about five across [lo, hi] (so an interval
 * 90 points wide reads −40 … +40, not just the margins), and ±margin too where it is at least
 * TICK_GAP px from every other label (on a wide axis the shaded band shows it).
 */
export function forestTicks(lo: number, hi: number, margin: number, pxPerUnit: number): { value: number; label: string }[] {
  if (!(hi > lo) || !Number.isFinite(lo) || !Number.isFinite(hi)) return [];
  const magnitude = 10 ** Math.floor(Math.log10((hi - lo) / 5));
  const steps = [1, 2, 5, 10].map((m) => m * magnitude);
  const step = steps.reduce((best, s) => (Math.abs((hi - lo) / s - 5) < Math.abs((hi - lo) / best - 5) ? s : best));
  const decimals = decimalsFor(step);
  const ticks: { value: number; label: string }[] = [];
  for (let k = Math.ceil(lo / step); k * step <= hi; k++) {
    const value = Math.abs(k) < 1e-9 ? 0 : k * step;
    ticks.push({ value, label: value === 0 ? "0" : sign(value, decimals) });
  }
  for (const value of [-margin, margin]) {
    if (value < lo || value > hi || !(margin > 0)) continue;
    if (ticks.every((t) => Math.abs(t.value - value) * pxPerUnit >= TICK_GAP)) ticks.push({ value, label: sign(value, decimalsFor(margin)) });
  }
  return ticks.sort((a, b) => a.value - b.value);
}

function sign(v: number, decimals = 1): string {
  return `${v > 0 ? "+" : v < 0 ? "−" : ""}${Math.abs(v).toFixed(decimals)}`;
}
