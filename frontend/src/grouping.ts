// Seed groups on the client, the same way backend/aggregate.py forms them, so the labels of
// per-run curves on the compare page match the labels of the server's grouped curves. The
// method's name itself comes from the server (RunDetail.method).

/** Fields that do not change what is learned (or that aggregation is over). */
export const NOT_IN_GROUP = [
  "seed",
  "torch_threads",
  "device",
  "cpus",
  "gpus",
  "checkpoint_interval",
  "keep_checkpoints",
  "train_episode_log_interval",
  "eval_interval",
] as const;

export interface GroupableRun {
  id: number;
  config: Record<string, unknown>;
  /** The server's name for the method (RunDetail.method, from the fusion table). */
  method: string;
}

export interface RunGroup {
  key: string;
  label: string;
  runIds: number[];
  config: Record<string, unknown>;
}

export function groupConfig(config: Record<string, unknown>, ignore: readonly string[] = []): Record<string, unknown> {
  const skip = new Set<string>([...NOT_IN_GROUP, ...ignore]);
  const out: Record<string, unknown> = {};
  for (const k of Object.keys(config).sort()) if (!skip.has(k)) out[k] = config[k];
  return out;
}

// Python prints 0.2 as "0.2" and 1.0 as "1.0"; keep the labels identical to the server's.
function formatValue(v: unknown): string {
  if (typeof v === "number") return Number.isInteger(v) ? `${v}.0` : String(v);
  if (typeof v === "boolean") return v ? "True" : "False";
  return String(v);
}

function canonical(value: Record<string, unknown>): string {
  return JSON.stringify(value, Object.keys(value).sort());
}

/**
 * Runs grouped by config minus seed (and `ignore`), in order of first appearance. Groups that
 * share a method label get the (up to three) fields that tell them apart appended.
 */
export function groupRuns(runs: GroupableRun[], ignore: readonly string[] = []): RunGroup[] {
  const byKey = new Map<string, RunGroup>();
  for (const run of runs) {
    const cfg = groupConfig(run.config, ignore);
    const key = canonical(cfg);
    let group = byKey.get(key);
    if (!group) byKey.set(key, (group = { key, label: run.method, runIds: [], config: cfg }));
    group.runIds.push(run.id);
  }
  const groups = [...byKey.values()];
  const base = groups.map((g) => g.label);
  groups.forEach((g, i) => {
    const same = groups.filter((_o, j) => j !== i && base[j] === base[i]);
    if (!same.length) return;
    const diff = Object.keys(g.config)
      .sort()
      .filter((k) => same.some((o) => canonicalValue(o.config[k]) !== canonicalValue(g.config[k])));
    g.label += " (" + diff.slice(0, 3).map((k) => `${k}=${formatValue(g.config[k])}`).join(", ") + ")";
  });
  return groups;
}

function canonicalValue(v: unknown): string {
  return JSON.stringify(v ?? null);
}

/** A label per run: its group's label, plus the seed when the group has several runs. */
export function runLabels(runs: (GroupableRun & { seed?: number })[]): Map<number, string> {
  const out = new Map<number, string>();
  for (const g of groupRuns(runs)) {
    for (const id of g.runIds) {
      const run = runs.find((r) => r.id === id)!;
      const seed = run.seed ?? (run.config.seed as number | undefined);
      out.set(id, g.runIds.length > 1 || runs.length > 1 ? `${g.label} · seed ${seed ?? "?"} · #${id}` : g.label);
    }
  }
  return out;
}
