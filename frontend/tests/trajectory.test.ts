// @vitest-environment happy-dom
import { describe, expect, it } from "vitest";
import { mapExtent, trajectoryView, visits } from "../src/trajectory";
import type { FloorPlan } from "../src/types";

const a = { trajectory: [[0, 0, 0], [1, 0, 90]], shortest_path: [[0, 0], [1, 0]] };
const b = { trajectory: [[0, 0, 0], [0, 5, 0]], shortest_path: [[0, 0], [1, 0]] };

describe("top-down maps", () => {
  it("side by side maps share one square extent holding both episodes", () => {
    const [x0, y0, x1, y1] = mapExtent([a, b]);
    expect(x1 - x0).toBeCloseTo(y1 - y0);
    expect(x0 < 0 && x1 > 1 && y0 < 0 && y1 > 5).toBe(true);
    const [, , ax1, ay1] = mapExtent([a]);
    expect(ay1).toBeLessThan(y1); // alone, the short episode gets a smaller box (>= 2 m)
    expect(ax1).toBeGreaterThan(1);
    const views = [a, b].map((e) => trajectoryView(e, undefined, 200, mapExtent([a, b])));
    expect(views[0].el.getAttribute("viewBox")).toBe(views[1].el.getAttribute("viewBox"));
  });

  it("draws the floor plan under the paths, walls in the plan's colour", () => {
    const view = trajectoryView(a);
    const plan: FloorPlan = {
      scene_id: "s",
      bounds: [0, 0, 4, 4],
      free: [[0, 0, 4, 4]],
      walls: [[-0.05, 0, 0.05, 4], [0, 1.95, 1, 2.05]],
      furniture: [],
      doors: [[1, 1.95, 2, 2.05]],
      colours: { free: "#969696", walls: "#323232", furniture: "#323232", doors: "#cdb996" },
    };
    view.setPlan(plan);
    const walls = view.el.querySelectorAll("g.floor-plan g.walls rect");
    expect(walls.length).toBe(2);
    expect(view.el.querySelector("g.floor-plan g.walls")?.getAttribute("fill")).toBe("#323232");
    // (x, y) of the plan is (x, -y) in the SVG: the wall from y=1.95 to 2.05 starts at -2.05.
    expect(Number(walls[1].getAttribute("y"))).toBeCloseTo(-2.05);
    expect(Number(walls[1].getAttribute("height"))).toBeCloseTo(0.1);
    expect(view.el.firstElementChild?.getAttribute("class")).toBe("floor-plan"); // under all
    view.setPlan(plan);
    expect(view.el.querySelectorAll("g.floor-plan g.walls rect").length).toBe(2); // replaced
  });
});

describe("visits", () => {
  it("counts the steps spent at each place (turns and bumps too), in order of first visit", () => {
    const traj = [[0, 0, 0], [0, 0, 90], [0.5, 0, 90], [0.5, 0, 90], [0.5, 0, 180], [0, 0, 180]];
    expect(visits(traj)).toEqual([
      { x: 0, y: 0, steps: 3 },
      { x: 0.5, y: 0, steps: 3 },
    ]);
  });

  it("draws a cell per place, hidden until asked, more opaque where more steps were spent", () => {
    const view = trajectoryView({ trajectory: [[0, 0, 0], [0, 0, 90], [0.5, 0, 90]], shortest_path: [[0, 0], [0.5, 0]] });
    const layer = view.el.querySelector("g.visits")!;
    expect(layer.getAttribute("visibility")).toBe("hidden");
    const cells = [...layer.querySelectorAll("rect")];
    expect(cells.map((c) => c.getAttribute("data-steps"))).toEqual(["2", "1"]);
    expect(Number(cells[0].getAttribute("fill-opacity"))).toBeGreaterThan(Number(cells[1].getAttribute("fill-opacity")));
    expect(Number(cells[0].getAttribute("width"))).toBeCloseTo(0.5); // the path's grid spacing
    view.setHeat(true);
    expect(layer.getAttribute("visibility")).toBe("visible");
  });
});
