// What the compare page shows, kept in its URL so a comparison can be bookmarked and shared.
import type { Axis, Band } from "../types";

export type Mode = "runs" | "groups";

export interface CompareView {
  key: string;
  mode: Mode;
  band: Band;
  axis: Axis;
  smooth: number;
  split: "val" | "test";
}

export function clampSmooth(x: number): number {
  return Number.isFinite(x) ? Math.min(0.99, Math.max(0, x)) : 0;
}

export function viewFromParams(params: URLSearchParams): CompareView {
  return {
    key: params.get("key") ?? "",
    mode: params.get("mode") === "groups" ? "groups" : "runs",
    band: params.get("band") === "ci95" ? "ci95" : "std",
    axis: params.get("axis") === "env_steps" ? "env_steps" : "update",
    smooth: clampSmooth(Number(params.get("smooth") ?? 0)),
    split: params.get("split") === "val" ? "val" : "test",
  };
}

/** The page's hash for the runs and the view (defaults left out). */
export function viewHash(ids: number[], v: CompareView): string {
  const p = new URLSearchParams({ runs: ids.join(",") });
  if (v.key) p.set("key", v.key);
  if (v.mode !== "runs") p.set("mode", v.mode);
  if (v.band !== "std") p.set("band", v.band);
  if (v.axis !== "update") p.set("axis", v.axis);
  if (v.smooth) p.set("smooth", v.smooth.toFixed(2));
  if (v.split !== "test") p.set("split", v.split);
  return `#/compare?${p.toString().replace(/%2C/g, ",").replace(/%2F/g, "/")}`;
}
