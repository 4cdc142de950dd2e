// A swept field's chart: the metric against the field's values, one point per run (seed) and
// the mean with its 95 % Student-t interval per value. Numbers come from GET /api/sweeps/{id};
// nothing is computed here but where to draw them (d3's scales and axes).
import { axisBottom, axisLeft } from "d3-axis";
import { scaleLinear, scalePoint } from "d3-scale";
import { select } from "d3-selection";
import { svg } from "./dom";
import type { SweepField, SweepValue } from "./types";

const WIDTH = 560;
const HEIGHT = 250;
const M = { top: 12, right: 16, bottom: 40, left: 48 };
// A fraction's interval past [0, 100] % holds no run (2 seeds: t = 12.7): drawn cut there, its
// numbers (the table, data-low / data-high) stay scipy's.
export const RANGE: [number, number] = [0, 100];

/** A grid value as the axis and the table write it (null, strings, numbers, JSON). */
export function valueText(v: unknown): string {
  if (v === null || v === undefined) return "null";
  return typeof v === "object" ? JSON.stringify(v) : String(v);
}

/** "test SPL (best val checkpoint)" -> "test SPL": an axis title's room. */
export function shortLabel(metricLabel: string): string {
  return metricLabel.split(" (")[0];
}

const cut = (v: number) => Math.min(RANGE[1], Math.max(RANGE[0], v));

/** The y range: every point and (cut) interval, padded, within [0, 100]. */
export function yDomain(values: SweepValue[]): [number, number] {
  const ys: number[] = [];
  for (const v of values) {
    for (const p of v.points) ys.push(p.metric);
    if (v.low !== null && v.high !== null) ys.push(cut(v.low), cut(v.high));
  }
  if (!ys.length) return RANGE;
  const lo = Math.min(...ys);
  const hi = Math.max(...ys);
  const pad = Math.max(2, 0.08 * (hi - lo));
  return [Math.max(RANGE[0], lo - pad), Math.min(RANGE[1], hi + pad)];
}

export function fieldChart(field: SweepField, metricLabel: string): SVGSVGElement {
  const root = svg("svg", {
    class: "sweep-chart",
    "data-field": field.field,
    viewBox: `0 0 ${WIDTH} ${HEIGHT}`,
    width: "100%",
    role: "img",
    "aria-label": `${metricLabel} against ${field.field}`,
  });
  const x = scalePoint<string>()
    .domain(field.values.map((v) => valueText(v.value)))
    .range([M.left, WIDTH - M.right])
    .padding(0.5);
  const y = scaleLinear().domain(yDomain(field.values)).nice().range([HEIGHT - M.bottom, M.top]);
  const s = select(root);
  s.append("g")
    .attr("class", "axis axis-x")
    .attr("transform", `translate(0,${HEIGHT - M.bottom})`)
    .call(axisBottom(x));
  s.append("g").attr("class", "axis axis-y").attr("transform", `translate(${M.left},0)`).call(axisLeft(y).ticks(5));
  s.append("text").attr("class", "axis-title").attr("x", (M.left + WIDTH - M.right) / 2).attr("y", HEIGHT - 6).attr("text-anchor", "middle").text(field.field);
  s.append("text")
    .attr("class", "axis-title")
    .attr("transform", `translate(12,${(M.top + HEIGHT - M.bottom) / 2}) rotate(-90)`)
    .attr("text-anchor", "middle")
    .text(`${shortLabel(metricLabel)} (%)`);
  const seeds = [...new Set(field.values.flatMap((v) => v.points.map((p) => p.seed)))].sort((a, b) => a - b);
  const spread = (seed: number) => (seeds.indexOf(seed) - (seeds.length - 1) / 2) * 6;
  for (const v of field.values) {
    const cx = x(valueText(v.value)) ?? 0;
    const g = s.append("g").attr("class", "sweep-value").attr("data-value", valueText(v.value));
    for (const p of v.points) {
      g.append("circle")
        .attr("class", "sweep-point")
        .attr("cx", cx - 14 + spread(p.seed))
        .attr("cy", y(p.metric))
        .attr("r", 4)
        .attr("data-run", p.run)
        .attr("data-seed", p.seed)
        .attr("data-metric", p.metric)
        .append("title")
        .text(`run #${p.run}, seed ${p.seed}: ${p.metric.toFixed(1)}`);
    }
    if (v.mean === null) continue;
    if (v.n > 1 && v.low !== null && v.high !== null) {
      g.append("line")
        .attr("class", "sweep-interval")
        .attr("x1", cx + 10)
        .attr("x2", cx + 10)
        .attr("y1", y(cut(v.low)))
        .attr("y2", y(cut(v.high)))
        .attr("data-low", v.low)
        .attr("data-high", v.high);
    }
    const my = y(v.mean);
    g.append("path")
      .attr("class", "sweep-mean")
      .attr("d", `M${cx + 10},${my - 6}L${cx + 16},${my}L${cx + 10},${my + 6}L${cx + 4},${my}Z`)
      .attr("data-mean", v.mean)
      .attr("data-n", v.n)
      .append("title")
      .text(`mean ${v.mean.toFixed(1)}${v.n > 1 && v.low !== null && v.high !== null ? ` [${v.low.toFixed(1)}, ${v.high.toFixed(1)}]` : ""}, n = ${v.n}`);
  }
  return root;
}
