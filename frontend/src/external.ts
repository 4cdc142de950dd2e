// Runs trained elsewhere (runs.source other than "worker"): a script logging through the
// avnav client, or an import of TensorBoard logs or a SoundSpaces run folder. Such a run has
// what it logged and nothing more: any metric keys (the catalog's keep their meaning), maybe
// episodes and floor plans, no checkpoints, log, recording or 3D view.
import { h } from "./dom";
import type { RunSummary } from "./types";

export type Source = RunSummary["source"];

/** Every source, in the server's order (trainer/tracking.py SOURCES). */
export const SOURCES = ["worker", "client", "tensorboard", "soundspaces"] as const satisfies readonly Source[];
// The build fails when the server's sources gain one this list lacks.
const _everySource: Exclude<Source, (typeof SOURCES)[number]> extends never ? true : never = true;
void _everySource;

/** How the dashboard names a source: the run list's filter, its badges and the run header. */
export const SOURCE_TEXT: Record<Source, string> = {
  worker: "trained here",
  client: "client script",
  tensorboard: "TensorBoard import",
  soundspaces: "SoundSpaces import",
};

export function isSource(v: string | null): v is Source {
  return v !== null && (SOURCES as readonly string[]).includes(v);
}

export function isExternal(run: { source?: Source }): boolean {
  return (run.source ?? "worker") !== "worker";
}

/** The x of a run's own curves: a worker's updates; a run trained elsewhere logs at its own
 * steps (SoundSpaces counts frames). */
export function defaultXLabel(source: Source): string {
  if (source === "worker") return "update";
  return source === "soundspaces" ? "frames" : "step";
}

/**
 * ``config.x_axis`` of an imported run: {metric key: what its x is} (a SoundSpaces eval curve
 * over checkpoint indices, say); anything else in it is ignored.
 */
export function xAxisLabels(config: Record<string, unknown> | null | undefined): Map<string, string> {
  const out = new Map<string, string>();
  const raw = config?.x_axis;
  if (!raw || typeof raw !== "object" || Array.isArray(raw)) return out;
  for (const [key, text] of Object.entries(raw as Record<string, unknown>)) {
    if (typeof text === "string" && text.trim()) out.set(key, text.trim());
  }
  return out;
}

/**
 * An x_axis text as an axis label: without its explanation in brackets ("checkpoint index (the
 * checkpoints do not say their step)" -> "checkpoint index"), at most 32 characters; the chart's
 * note says it whole.
 */
export function shortXLabel(text: string): string {
  const short = text.replace(/\s*\(.*\)\s*$/, "").trim() || text.trim();
  return short.length > 32 ? `${short.slice(0, 31)}…` : short;
}

/** The x label of ``key``'s chart: its own (config.x_axis, short) else the source's. */
export function xLabelFor(key: string, source: Source, xAxis: Map<string, string>): string {
  const own = xAxis.get(key);
  return own !== undefined ? shortXLabel(own) : defaultXLabel(source);
}

/**
 * The panels of a run trained elsewhere: every key it logged but ``skip`` (the beta plot's),
 * the catalog's keys first in the catalog's order, then the others by name.
 */
export function externalPanels(logged: readonly string[], catalog: readonly string[], skip: readonly string[] = []): string[] {
  const keys = new Set(logged.filter((k) => !skip.includes(k)));
  const known = catalog.filter((k) => keys.has(k));
  const rest = [...keys].filter((k) => !catalog.includes(k)).sort();
  return [...known, ...rest];
}

/** ``items`` in pieces of at most ``size`` (the metrics endpoint takes 32 keys a request). */
export function chunks<T>(items: readonly T[], size: number): T[][] {
  const out: T[][] = [];
  for (let i = 0; i < items.length; i += size) out.push(items.slice(i, i + size));
  return out;
}

/**
 * The earliest of several stream cursors ("<point id>.<episode id>."): a stream opened from it
 * may repeat a point (merged as the same x), never miss one.
 */
export function earliestCursor(cursors: readonly string[]): string {
  const parse = (c: string) => c.split(".").map((p) => (p === "" ? Infinity : Number(p)));
  let best: string | null = null;
  for (const c of cursors) {
    if (best === null) {
      best = c;
      continue;
    }
    const [pa, ea] = parse(c);
    const [pb, eb] = parse(best);
    if (pa < pb || (pa === pb && ea < eb)) best = c;
  }
  return best ?? "";
}

/** A run trained elsewhere says where from (the run list and its page). */
export function sourceBadge(source: Source, id?: string): HTMLElement {
  return h("span", { id: id ?? null, class: `badge source-badge source-${source}`, "data-source": source, title: `${SOURCE_TEXT[source]}: trained elsewhere` }, source);
}

/**
 * The compare chart's x label for ``key`` over ``runs``: the runs' own (config.x_axis) when
 * those that name one agree; runs all trained elsewhere count in their own steps (both axes
 * are the same there); else the axis chosen.
 */
export function compareXLabel(runs: readonly { source?: Source; config: Record<string, unknown> }[], key: string, axis: "update" | "env_steps"): string {
  const own = new Set(runs.map((r) => xAxisLabels(r.config).get(key)).filter((t): t is string => t !== undefined));
  if (own.size === 1) return shortXLabel([...own][0]);
  const sources = new Set(runs.map((r) => r.source ?? "worker"));
  if (runs.length && !sources.has("worker")) return sources.size === 1 ? defaultXLabel([...sources][0]) : "step";
  return axis === "update" ? "update" : "frames";
}
