// A forest plot of a paired comparison: one row per same-seed pair (its interval over
// episodes) and the overall difference (its interval over seeds), with the zero line and the
// equivalence margin. Numbers come from GET /api/compare; nothing is computed here.
import { svg } from "./dom";
import type { Comparison, Interval } from "./types";

const ROW = 22;
const LEFT = 190; // row labels
const RIGHT = 100; // interval text
const WIDTH = 660;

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
  // Axis: zero and the margins, labelled.
  for (const v of [-c.margin, 0, c.margin]) {
    const t = svg("text", { class: "forest-tick", x: x(v), y: bottom + 14, "text-anchor": "middle" });
    t.textContent = v === 0 ? "0" : sign(v);
    root.appendChild(t);
  }
  return root;
}

function sign(v: number): string {
  return `${v > 0 ? "+" : v < 0 ? "−" : ""}${Math.abs(v).toFixed(1)}`;
}
