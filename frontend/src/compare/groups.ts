// What the compare page knows of a group of runs (a cell of the results table): whether two
// groups can be compared on shared episodes, and which config fields set them apart.
import type { RunDetail } from "../types";

/** A config's simulator version (trainer/config.py sim_version_of: older configs lack it). */
const LEGACY_SIM_VERSION = 1;

/** Fields that change nothing learned, or that a group is over (backend/aggregate.py
 * NOT_IN_GROUP): never a difference between two methods. */
const NOT_IN_GROUP = new Set([
  "seed", "torch_threads", "device", "cpus", "gpus", "checkpoint_interval", "keep_checkpoints",
  "train_episode_log_interval", "eval_interval", "test_draws", "probe", "x_axis",
]); // prettier-ignore

/** The field a comparison of methods is about (the other differences are confounds). */
export const METHOD_FIELD = "fusion";

export interface Comparable {
  dataset: string;
  sounds: string;
  simVersion: string;
}

/** What pairing on episode ids needs alike (backend/aggregate.py compare refuses the rest). */
export function comparableOf(runs: RunDetail[]): Comparable {
  const one = (f: (r: RunDetail) => unknown) => [...new Set(runs.map((r) => String(f(r))))].sort().join(" + ");
  return {
    dataset: one((r) => r.dataset),
    sounds: one((r) => r.sounds),
    simVersion: one((r) => r.config.sim_version ?? LEGACY_SIM_VERSION),
  };
}

/** Why B cannot be compared with A ("sounds: unheard vs heard"), or null when it can. */
export function incomparable(a: Comparable, b: Comparable): string | null {
  const parts: string[] = [];
  if (a.dataset !== b.dataset) parts.push(`dataset ${b.dataset} vs ${a.dataset}`);
  if (a.sounds !== b.sounds) parts.push(`sounds ${b.sounds} vs ${a.sounds}`);
  if (a.simVersion !== b.simVersion) parts.push(`simulator v${b.simVersion} vs v${a.simVersion}`);
  return parts.length ? parts.join(", ") : null;
}

export interface FieldDiff {
  field: string;
  a: string;
  b: string;
}

const shown = (v: unknown) => (typeof v === "string" ? v : JSON.stringify(v));

/** The config fields whose values differ between the runs of A and those of B (each side's
 * values joined by "/"), the method first. */
export function configDiff(a: RunDetail[], b: RunDetail[]): FieldDiff[] {
  const fields = new Set([...a, ...b].flatMap((r) => Object.keys(r.config)));
  const values = (runs: RunDetail[], f: string) => [...new Set(runs.map((r) => shown(r.config[f] ?? null)))].sort();
  const out: FieldDiff[] = [];
  for (const f of [...fields].sort()) {
    if (NOT_IN_GROUP.has(f)) continue;
    const [va, vb] = [values(a, f), values(b, f)];
    if (va.join("\u0000") !== vb.join("\u0000")) out.push({ field: f, a: va.join("/"), b: vb.join("/") });
  }
  return out.sort((x, y) => Number(y.field === METHOD_FIELD) - Number(x.field === METHOD_FIELD));
}
