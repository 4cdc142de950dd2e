// Parallel coordinates of a sweep of two or more fields: one vertical axis per swept field and
// one for the metric, each scored run a line across them. Dragging along an axis (d3-brush)
// keeps the runs whose value there lies in the dragged range; brushes on several axes keep the
// runs inside all of them, which the page then offers to compare.
import { axisLeft } from "d3-axis";
import { brushY, type D3BrushEvent } from "d3-brush";
import { scaleLinear, scalePoint } from "d3-scale";
import { select } from "d3-selection";
import { svg } from "./dom";
import { shortLabel, valueText } from "./sweep-chart";
import type { SweepRun, SweepView } from "./types";

const HEIGHT = 280;
const M = { top: 28, right: 72, bottom: 16, left: 64 };
const AXIS_GAP = 170; // px between two axes at most
const BRUSH_HALF = 12;
export const METRIC_AXIS = "metric";

export interface Parcoords {
  element: SVGSVGElement;
  /** The brushed runs (null: no brush, every run is in). */
  selected(): number[] | null;
}

export function parallelCoordinates(view: SweepView, onSelect: (ids: number[] | null) => void): Parcoords {
  const runs = view.runs.filter((r): r is SweepRun & { metric: number } => r.metric !== null);
  const dims = [...view.fields, METRIC_AXIS];
  const width = M.left + M.right + AXIS_GAP * (dims.length - 1);
  const root = svg("svg", {
    id: "sweep-parcoords",
    viewBox: `0 0 ${width} ${HEIGHT}`,
    width: "100%",
    style: `max-width:${width * 1.4}px`,
    role: "img",
    "aria-label": `parallel coordinates of ${view.fields.join(", ")} and ${view.metric_label}`,
  });
  const x = scalePoint<string>().domain(dims).range([M.left, width - M.right]);
  const orders = new Map(view.per_field.map((f) => [f.field, f.values.map((v) => valueText(v.value))]));
  const metrics = runs.map((r) => r.metric);
  const lo = Math.min(...metrics);
  const hi = Math.max(...metrics);
  const metricScale = scaleLinear()
    .domain(lo === hi ? [lo - 1, hi + 1] : [lo, hi])
    .nice()
    .range([HEIGHT - M.bottom, M.top]);
  const fieldScales = new Map(
    view.fields.map((f) => [f, scalePoint<string>().domain(orders.get(f) ?? []).range([HEIGHT - M.bottom, M.top]).padding(0.2)]),
  );
  /** A run's height on an axis. */
  const at = (r: SweepRun & { metric: number }, dim: string): number =>
    dim === METRIC_AXIS ? metricScale(r.metric) : (fieldScales.get(dim)!(valueText(r.values[dim])) ?? 0);

  const s = select(root);
  const colour = scaleLinear<string>().domain([lo, hi === lo ? lo + 1 : hi]).range(["#9db4e8", "#1a3f99"]);
  const lines = s
    .append("g")
    .attr("class", "pc-lines")
    .selectAll("path")
    .data(runs)
    .join("path")
    .attr("class", "pc-line")
    .attr("data-run", (r) => r.id)
    .attr("stroke", (r) => colour(r.metric))
    .attr("d", (r) => dims.map((d, i) => `${i ? "L" : "M"}${x(d)},${at(r, d)}`).join(""));
  lines.append("title").text((r) => `run #${r.id} (seed ${r.seed}): ${r.metric.toFixed(1)}`);

  const ranges = new Map<string, [number, number]>();
  let selected: number[] | null = null;
  const update = () => {
    const active = [...ranges.entries()];
    selected = active.length
      ? runs.filter((r) => active.every(([d, [y0, y1]]) => at(r, d) >= y0 && at(r, d) <= y1)).map((r) => r.id)
      : null;
    const keep = new Set(selected ?? []);
    lines.classed("pc-dim", (r) => selected !== null && !keep.has(r.id)).classed("pc-kept", (r) => keep.has(r.id));
    onSelect(selected);
  };

  for (const d of dims) {
    const g = s.append("g").attr("class", "pc-axis").attr("data-dim", d).attr("transform", `translate(${x(d)},0)`);
    if (d === METRIC_AXIS) g.call(axisLeft(metricScale).ticks(5));
    else g.call(axisLeft(fieldScales.get(d)!));
    g.append("text").attr("class", "pc-title").attr("y", M.top - 12).attr("text-anchor", "middle").text(d === METRIC_AXIS ? `${shortLabel(view.metric_label)} (%)` : d);
    const brush = brushY<unknown>()
      .extent([
        [-BRUSH_HALF, M.top - 4],
        [BRUSH_HALF, HEIGHT - M.bottom + 4],
      ])
      .on("start brush end", (event: D3BrushEvent<unknown>) => {
        const sel = event.selection as [number, number] | null;
        if (sel) ranges.set(d, sel);
        else ranges.delete(d);
        update();
      });
    g.append("g").attr("class", "pc-brush").call(brush);
  }
  return { element: root, selected: () => selected };
}
