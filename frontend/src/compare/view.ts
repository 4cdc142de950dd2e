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
  /** The paired comparison: groups A and B ("label|sounds", as the results table names its
   * cells), further B groups tested with it as one family (Holm), metric and margin. */
  a: string;
  b: string;
  family: string[];
  metric: string;
  margin: number;
  /** Claims to open on, as `avnav study --claim` writes them ("crfn:concat,crfn:crfn-nofc"),
   * on `sounds`: the first is A − B, all of them the family. Resolved (to a, b, family) once
   * the runs are loaded, then left out of the URL. */
  claims: string;
  sounds: string;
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
    a: params.get("a") ?? "",
    b: params.get("b") ?? "",
    family: (params.get("vs") ?? "").split(";").filter(Boolean),
    metric: ["spl", "sr", "sna"].includes(params.get("metric") ?? "") ? params.get("metric")! : "spl",
    margin: marginOf(params.get("margin")),
    claims: params.get("claims") ?? "",
    sounds: params.get("sounds") ?? "",
  };
}

function marginOf(text: string | null): number {
  const m = Number(text ?? 2);
  return Number.isFinite(m) && m > 0 && m <= 100 ? m : 2;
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
  if (v.claims) {
    p.set("claims", v.claims);
    if (v.sounds) p.set("sounds", v.sounds);
  }
  if (v.a) p.set("a", v.a);
  if (v.b) p.set("b", v.b);
  if (v.family.length) p.set("vs", v.family.join(";"));
  if (v.metric !== "spl") p.set("metric", v.metric);
  if (v.margin !== 2) p.set("margin", String(v.margin));
  return `#/compare?${p.toString().replace(/%2C/g, ",").replace(/%2F/g, "/").replace(/%7C/g, "|").replace(/%3A/g, ":").replace(/%3B/g, ";")}`;
}
