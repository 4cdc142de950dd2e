// JSON shapes of the API. Those with a response model in backend/api/schemas.py are the
// types generated from the OpenAPI document (api-schema.ts, `make types`); the rest (routes
// that answer plain dicts, stream events) are declared here, only what the UI reads.
import type { components } from "./api-schema";

type Schemas = components["schemas"];

export type RunSummary = Schemas["RunOut"];
export type RunDetail = Schemas["RunDetail"];
export type RunBatch = Schemas["RunBatch"];
/** Test episodes of the best val checkpoint, in %, with intervals over episodes. */
export type RunResult = Schemas["RunResult"];
export type RunPage = Schemas["RunPage"];
export type Series = Schemas["Series"];
export type Metrics = Schemas["Metrics"];
export type Episode = Schemas["EpisodeOut"];
export type EpisodePage = Schemas["EpisodePage"];
/** A scene from above, layers drawn in this order. */
export type FloorPlan = Schemas["FloorPlanOut"];
/** A rectangle (x0, y0, x1, y1) in metres, y up. */
export type Rect = FloorPlan["bounds"];
export type Problem = Schemas["Problem"];
export type SweepOut = Schemas["SweepOut"];
/** A study shipped as result bundles (results/<name>/). */
export type ShippedStudy = Schemas["ShippedStudy"];
export type ShippedImport = Schemas["ShippedImport"];
/** One checkpoint's evaluation on a split, in %. */
export type Evaluation = Schemas["Evaluation"];
export type Health = Schemas["HealthOut"];
export type Worker = Schemas["WorkerOut"];
export type Preset = Schemas["PresetOut"];
export type Fusion = Schemas["FusionOut"];

export type Status = RunSummary["status"];
export type Axis = Series["axis"];
export type Band = "std" | "ci95";

export const TERMINAL: readonly Status[] = ["finished", "failed", "cancelled"];

/** SPL / SR / SNA in %, each with the half-width of its 95 % interval. */
export interface Scores {
  spl: number;
  spl_ci95: number;
  success: number;
  success_ci95: number;
  sna: number;
  sna_ci95: number;
}

/** A `run` event of GET /api/events (queries.STATE_FIELDS plus the id and the ETA). */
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
  /** Seconds left at the current frames/s (running runs only), computed by the server. */
  eta_seconds: number | null;
  /** What a running run is doing now (training, a val check, the test...). */
  phase: string | null;
}

/** A run stream's `progress` event, after each update. */
export type RunProgress = Pick<RunSummary, "update" | "env_steps" | "progress" | "fps" | "eta_seconds" | "phase">;

/** One item of a run stream's `points` event. */
export interface LivePoint {
  key: string;
  update: number;
  env_steps: number;
  value: number;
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

