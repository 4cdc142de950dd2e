// Top-down view of one episode: the agent's path, the shortest path, start, goal and the agent
// at a chosen step. Same colours as the paper's maps (trainer/sim/topdown.py): the path goes
// from dark blue to light blue over time, the shortest path is green, start blue, goal red.
// Under the paths, the scene's floor plan (rooms, walls, doors, furniture) once it is fetched.
import { svg } from "./dom";
import type { Episode, FloorPlan, Rect } from "./types";

const PATH_DARK = [8, 36, 110]; // #08246e
const PATH_LIGHT = [120, 200, 255]; // #78c8ff
const SHORTEST = "rgb(0,200,0)";
const START = "rgb(0,0,200)";
const GOAL = "rgb(200,0,0)";

export function pathColour(t: number): string {
  const c = PATH_DARK.map((d, i) => Math.round((1 - t) * d + t * PATH_LIGHT[i]));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

export interface TrajectoryView {
  el: SVGSVGElement;
  steps: number;
  /** Moves the agent marker to step `t` (clamped); returns the pose shown. */
  setStep(t: number): { step: number; x: number; y: number; heading: number | null } | null;
  /** Draws the scene's floor plan under the paths. */
  setPlan(plan: FloorPlan): void;
  /** Shows or hides the heat map of visits (where the agent spent its steps). */
  setHeat(on: boolean): void;
}

export interface Visit {
  x: number;
  y: number;
  /** Steps spent there: arrivals, turns and bumps into walls all count. */
  steps: number;
}

/** Where the agent spent its steps, one entry per position it stood on (the nav graph's nodes),
 * in order of first visit. */
export function visits(trajectory: number[][]): Visit[] {
  const byPlace = new Map<string, Visit>();
  for (const p of trajectory.filter((q) => q.length >= 2)) {
    const key = `${p[0].toFixed(4)},${p[1].toFixed(4)}`;
    const seen = byPlace.get(key);
    if (seen) seen.steps += 1;
    else byPlace.set(key, { x: p[0], y: p[1], steps: 1 });
  }
  return [...byPlace.values()];
}

/** The spacing of the places a path stands on (its shortest move), for heat-map cells. */
function cellSize(places: Visit[], fallback: number): number {
  let best = Infinity;
  for (let i = 1; i < places.length; i++) {
    const d = Math.hypot(places[i].x - places[i - 1].x, places[i].y - places[i - 1].y);
    if (d > 1e-6) best = Math.min(best, d);
  }
  return Number.isFinite(best) ? best : fallback;
}

type Paths = Pick<Episode, "trajectory" | "shortest_path">;

/** The square (x0, y0, x1, y1) a map shows: every path of `episodes` with a margin, at least
 * 2 m wide so that short episodes are not blown up. Maps side by side get the same one, so
 * that their paths compare by eye. */
const MARGIN = 0.08; // of the paths' span, on each side

export function mapExtent(episodes: Paths[]): Rect {
  const all = episodes.flatMap((e) => [...e.trajectory, ...e.shortest_path]).filter((p) => p.length >= 2);
  const xs = all.map((p) => p[0]);
  const ys = all.map((p) => p[1]);
  const [x0, x1, y0, y1] = all.length ? [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)] : [0, 1, 0, 1];
  const span = Math.max(x1 - x0, y1 - y0, 2);
  const half = span / 2 + span * MARGIN;
  const cx = (x0 + x1) / 2;
  const cy = (y0 + y1) / 2;
  return [cx - half, cy - half, cx + half, cy + half];
}

export function trajectoryView(episode: Paths, id?: string, size = 420, extent?: Rect): TrajectoryView {
  const traj = episode.trajectory.filter((p) => p.length >= 2);
  const best = episode.shortest_path.filter((p) => p.length >= 2);
  const [x0, y0, x1, y1] = extent ?? mapExtent([episode]);
  const w = x1 - x0;
  const pad = (w * MARGIN) / (1 + 2 * MARGIN); // the margin mapExtent leaves, for the scale bar
  // The plan has y up, SVG has y down: draw (x, -y).
  const root = svg("svg", {
    id,
    class: "trajectory",
    viewBox: `${x0} ${-y1} ${w} ${y1 - y0}`,
    width: size,
    height: size,
    role: "img",
    "aria-label": "top-down trajectory",
  });
  const r = w * 0.018;

  const planLayer = svg("g", { class: "floor-plan" });
  root.appendChild(planLayer);
  // The heat map: a cell per place, more opaque the more steps were spent there (hidden first).
  const places = visits(traj);
  const most = Math.max(1, ...places.map((v) => v.steps));
  const cell = cellSize(places, w * 0.03);
  const heat = svg("g", { class: "visits", visibility: "hidden" });
  for (const v of places) {
    heat.appendChild(
      svg("rect", {
        x: v.x - cell / 2,
        y: -v.y - cell / 2,
        width: cell,
        height: cell,
        fill: "rgb(255,120,0)",
        "fill-opacity": (0.15 + 0.75 * (v.steps / most)).toFixed(3),
        "data-steps": v.steps,
      }),
    );
  }
  root.appendChild(heat);
  const grid = svg("g", { class: "grid" });
  for (let gx = Math.ceil(x0); gx <= x1; gx++) grid.appendChild(svg("line", { x1: gx, x2: gx, y1: -y1, y2: -y0 }));
  for (let gy = Math.ceil(y0); gy <= y1; gy++) grid.appendChild(svg("line", { x1: x0, x2: x1, y1: -gy, y2: -gy }));
  root.appendChild(grid);

  const d = (pts: number[][]) => pts.map((p, i) => `${i ? "L" : "M"}${p[0]} ${-p[1]}`).join(" ");
  root.appendChild(svg("path", { class: "shortest-path", d: d(best) || "M0 0", stroke: SHORTEST, fill: "none" }));
  root.appendChild(svg("path", { class: "agent-path", d: d(traj) || "M0 0", stroke: pathColour(0), fill: "none" }));

  // Turns and collisions repeat a position: colour by distance walked, not by step.
  const moves: number[][] = [];
  for (const p of traj) {
    const last = moves[moves.length - 1];
    if (!last || Math.abs(last[0] - p[0]) > 1e-9 || Math.abs(last[1] - p[1]) > 1e-9) moves.push(p);
  }
  const steps = svg("g", { class: "agent-steps" });
  for (let i = 1; i < moves.length; i++) {
    const a = moves[i - 1];
    const b = moves[i];
    steps.appendChild(
      svg("line", { x1: a[0], y1: -a[1], x2: b[0], y2: -b[1], stroke: pathColour(moves.length > 2 ? (i - 1) / (moves.length - 2) : 0) }),
    );
  }
  root.appendChild(steps);

  const start = traj[0] ?? best[0];
  const goal = best[best.length - 1];
  if (start) root.appendChild(svg("circle", { class: "start", cx: start[0], cy: -start[1], r, fill: START }));
  if (goal) root.appendChild(svg("circle", { class: "goal", cx: goal[0], cy: -goal[1], r, fill: GOAL }));

  // A triangle pointing along +y; heading h turns it by -h (the sim's forward is (-sin h, cos h)).
  const marker = svg("g", { class: "agent-marker" });
  marker.appendChild(
    svg("path", { d: `M0 ${-1.6 * r} L${1.1 * r} ${1.1 * r} L0 ${0.5 * r} L${-1.1 * r} ${1.1 * r} Z`, fill: "#ffb000", stroke: "#333" }),
  );
  root.appendChild(marker);

  // A 1 m scale bar in the lower left corner.
  const bar = svg("g", { class: "scale-bar" });
  bar.appendChild(svg("line", { x1: x0 + pad * 0.5, x2: x0 + pad * 0.5 + 1, y1: -y0 - pad * 0.4, y2: -y0 - pad * 0.4 }));
  const label = svg("text", { x: x0 + pad * 0.5, y: -y0 - pad * 0.55, "font-size": w * 0.035 });
  label.textContent = "1 m";
  bar.appendChild(label);
  root.appendChild(bar);

  const setStep = (t: number) => {
    if (!traj.length) {
      marker.setAttribute("visibility", "hidden");
      return null;
    }
    const step = Math.max(0, Math.min(traj.length - 1, Math.round(t)));
    const p = traj[step];
    const heading = p.length > 2 ? p[2] : null;
    marker.setAttribute("visibility", "visible");
    marker.setAttribute("transform", `translate(${p[0]} ${-p[1]}) rotate(${-(heading ?? 0)})`);
    return { step, x: p[0], y: p[1], heading };
  };
  const setPlan = (plan: FloorPlan) => {
    planLayer.replaceChildren();
    for (const layer of ["free", "doors", "walls", "furniture"] as const) {
      const g = svg("g", { class: layer, fill: plan.colours[layer] });
      for (const [a, b, c, d] of plan[layer]) g.appendChild(svg("rect", { x: a, y: -d, width: c - a, height: d - b }));
      planLayer.appendChild(g);
    }
    root.classList.add("with-plan");
  };
  const setHeat = (on: boolean) => heat.setAttribute("visibility", on ? "visible" : "hidden");
  setStep(0);
  return { el: root, steps: traj.length, setStep, setPlan, setHeat };
}
