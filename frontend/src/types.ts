// JSON shapes of the API (backend/api/schemas.py and the routers); only what the UI reads.

export type Status = "queued" | "running" | "finished" | "failed" | "cancelled";
export type Axis = "update" | "env_steps";
export type Band = "std" | "ci95";

export const TERMINAL: readonly Status[] = ["finished", "failed", "cancelled"];

export interface RunSummary {
  id: number;
  name: string;
  status: Status;
  preset: string | null;
  sweep_id: number | null;
  seed: number;
  fusion: string;
  dataset: string;
  sounds: string;
  tags: string[];
  notes: string;
  created_at: string;
  started_at: string | null;
  finished_at: string | null;
  heartbeat_at: string | null;
  worker_id: string | null;
  attempts: number;
  progress: number;
  update: number;
  env_steps: number;
  num_updates: number;
  fps: number | null;
  eta_seconds: number | null;
  best_val_spl: number | null;
  best_val_sr: number | null;
  best_val_sna: number | null;
  has_recording: boolean;
  /** Hidden from run lists (GET /api/runs?archived=true lists these). */
  archived_at: string | null;
}

export interface RunDetail extends RunSummary {
  config: Record<string, unknown>;
  error: string | null;
  cancel_requested: boolean;
  /** Test episodes of the best val checkpoint, in %, with intervals over episodes. */
  result: RunResult | null;
  /** How results name the method (the fusion table's label, filled from the config). */
  method: string;
  /** The fusion learns beta_v, beta_a (CRFN's fusion controller). */
  learns_betas: boolean;
}

/** SPL / SR / SNA in %, each with the half-width of its 95 % interval. */
export interface Scores {
  spl: number;
  spl_ci95: number;
  success: number;
  success_ci95: number;
  sna: number;
  sna_ci95: number;
}

export interface RunResult extends Scores {
  split: string;
  checkpoint: number;
  episodes: number;
  draws: number;
}

export interface Page<T> {
  total: number;
  limit: number;
  offset: number;
  items: T[];
}

/** A `run` event of GET /api/events (queries.STATE_FIELDS plus the id). */
export interface RunState {
  id: number;
  status: Status;
  progress: number;
  update: number;
  env_steps: number;
  fps: number | null;
  best_val_spl: number | null;
  best_val_sr: number | null;
  best_val_sna: number | null;
}

export interface Series {
  key: string;
  axis: Axis;
  count: number;
  downsampled: boolean;
  x: number[];
  y: number[];
  y_min: number[];
  y_max: number[];
}

export interface Metrics {
  run_id: number;
  axis: Axis;
  series: Series[];
  last_point_id: number;
  /** Stream cursor: `/events?after=<cursor>` sends only what is newer than these series. */
  cursor: string;
}

/** One item of a run stream's `points` event. */
export interface LivePoint {
  key: string;
  update: number;
  env_steps: number;
  value: number;
}

export interface Episode {
  id: number;
  run_id: number;
  kind: string;
  update: number;
  env_steps: number;
  checkpoint_update: number | null;
  split: string;
  sounds: string;
  blank: string | null;
  /** What a modality probe put in place of the blanked input. */
  blank_mode: string | null;
  /** Evaluation draw k: actions sampled with seed + k. */
  draw: number;
  episode_id: string;
  scene_id: string;
  sound: string;
  success: number;
  spl: number;
  sna: number;
  softspl: number;
  num_steps: number;
  num_action: number;
  geodesic_distance: number;
  distance_to_goal: number;
  /** [x, y, heading in degrees] per step, metres in the plan (y up). */
  trajectory: number[][];
  /** [x, y] from start to goal. */
  shortest_path: number[][];
}

/** A rectangle (x0, y0, x1, y1) in metres, y up. */
export type Rect = [number, number, number, number];

/** GET /api/runs/{id}/scenes/{scene}/plan: a scene from above, layers drawn in this order. */
export interface FloorPlan {
  scene_id: string;
  bounds: Rect;
  free: Rect[];
  walls: Rect[];
  furniture: Rect[];
  doors: Rect[];
  colours: Record<string, string>;
}

export interface Preset {
  name: string;
  group: string;
  label: string;
  config: Record<string, unknown>;
}

export interface SchemaProperty {
  type?: string;
  title?: string;
  description?: string;
  default?: unknown;
  enum?: unknown[];
  minimum?: number;
  maximum?: number;
  exclusiveMinimum?: number;
  exclusiveMaximum?: number;
}

export interface ConfigSchema {
  properties: Record<string, SchemaProperty>;
  required?: string[];
}

export interface Problem {
  field: string;
  message: string;
}

export interface SweepOut {
  ids: number[];
  count: number;
  sweep_id: number | null;
  planned: number;
  dry_run: boolean;
}

export interface Worker {
  id: string;
  host: string;
  max_parallel: number;
  executor: string;
  heartbeat_at: string;
}

export interface Health {
  status: string;
  database: string;
  runs: Record<string, number>;
  token_required: boolean;
  workers: Worker[];
  /** Under `avnav up`: the worker it runs and restarts when it dies. */
  local_worker: {
    state: "starting" | "running" | "restarting" | "stopped";
    pid: number | null;
    restarts: number;
    last_exit: { code: number; how: string; at: string; requeued: number[] } | null;
  } | null;
}

export interface CurveGroup {
  label: string;
  runs: number[];
  x: number[];
  mean: (number | null)[];
  lower: (number | null)[];
  upper: (number | null)[];
  n: number[];
}

export interface Curves {
  key: string;
  axis: Axis;
  band: Band;
  band_meaning: string;
  groups: CurveGroup[];
}

export interface TableCell extends Scores {
  /** Runs (training seeds) in the cell. */
  n: number;
  runs: number[];
  /** Episodes per run and evaluation draws per run (distinct values over the cell's runs). */
  episodes: number[];
  draws: number[];
  /** The checkpoint (update) each run was scored at. */
  checkpoints: number[];
  /** What the interval is over: "seeds", or "episodes" for a single run (note says so). */
  over: "seeds" | "episodes";
  note: string | null;
}

export interface ResultsTable {
  split: string;
  blank: string | null;
  blank_mode: string | null;
  columns: string[];
  interval: string;
  /** Which episodes of which checkpoint, averaged how. */
  protocol: string;
  rows: { label: string; runs: number[]; cells: Partial<Record<"heard" | "unheard", TableCell>> }[];
}

export interface Interval {
  mean: number;
  low: number;
  high: number;
  half: number;
  n: number;
  over: string;
}

/** GET /api/compare: method A minus method B, paired on shared episodes (points). */
export interface Comparison {
  metric: string;
  split: string;
  margin: number;
  n_a: number;
  n_b: number;
  episodes: number;
  difference: Interval;
  p: number;
  p_equivalence: number;
  significant: boolean;
  equivalent: boolean;
  verdict: string;
  sentence: string;
  a: { label: string; runs: number[] };
  b: { label: string; runs: number[] };
  a_runs: number[];
  b_runs: number[];
  pairs: { seed: number; difference: Interval; p: number }[];
  draws: number[];
  checkpoints: Record<string, number>;
  probability_of_improvement: Interval;
}

/** GET /api/shipped: a study shipped as result bundles (results/<name>/). */
export interface ShippedStudy {
  name: string;
  title: string;
  runs: number;
  imported: number;
  tag: string;
}

export interface ShippedImport {
  name: string;
  tag: string;
  imported: number;
  present: number;
  run_ids: number[];
}

/** One checkpoint's evaluation on a split (GET /api/runs/{id}/evaluations), in %. */
export interface Evaluation {
  update: number;
  episodes: number;
  draws: number;
  spl: number;
  spl_low: number;
  spl_high: number;
  success: number;
  success_low: number;
  success_high: number;
  sna: number;
  sna_low: number;
  sna_high: number;
}
