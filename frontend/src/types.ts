// JSON shapes of the API. Those with a response model in backend/api/schemas.py are the
// types generated from the OpenAPI document (api-schema.ts, `make types`); the rest (routes
// that answer plain dicts, stream events) are declared here, only what the UI reads.
import type { components } from "./api-schema";

type Schemas = components["schemas"];

/** A run as every list and stream sends it (RunOut; the list items may add config fields). */
export type RunSummary = Omit<Schemas["RunListItem"], "fields">;
export type RunListItem = Schemas["RunListItem"];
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
/** A sweep's dry run: how long its runs should take, measured by the finished runs here. */
export type SweepEstimate = Schemas["SweepEstimate"];
/** A study shipped as result bundles (results/<name>/). */
export type ShippedStudy = Schemas["ShippedStudy"];
export type ShippedImport = Schemas["ShippedImport"];
/** One checkpoint's evaluation on a split, in %. */
export type Evaluation = Schemas["Evaluation"];
export type Health = Schemas["HealthOut"];
/** When the running and queued runs should be done (GET /api/queue). */
export type Queue = Schemas["QueueOut"];
export type RunForecast = Schemas["RunForecastOut"];
export type Worker = Schemas["WorkerOut"];
export type Preset = Schemas["PresetOut"];
export type Fusion = Schemas["FusionOut"];
export type MetricCatalog = Schemas["MetricCatalog"];
export type RunLog = Schemas["RunLog"];

export type Status = RunSummary["status"];
export type Axis = Series["axis"];
export type Band = "std" | "ci95";

/** Every run state, in the server's order (trainer/tracking.py STATUSES). */
export const STATUSES = ["queued", "running", "finished", "failed", "cancelled"] as const satisfies readonly Status[];
// The build fails when the server's states (the generated Status) gain one this list lacks.
const _everyStatus: Exclude<Status, (typeof STATUSES)[number]> extends never ? true : never = true;
void _everyStatus;
export const TERMINAL: readonly Status[] = ["finished", "failed", "cancelled"];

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
  /** While a running run is stalled, when it last moved (backend/stalls.py); else null. */
  stalled_at: string | null;
}

/** A run stream's `progress` event, after each update. */
export type RunProgress = Pick<RunSummary, "update" | "env_steps" | "progress" | "fps" | "eta_seconds" | "phase" | "stalled_at">;

/** A run's or a sweep's event (finished, failed, stalled): a toast, a desktop notification. */
export type Notice = Schemas["NoticeOut"];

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
  /** The launch form's card for the field (RunConfig's SECTIONS). */
  section?: string;
}

export interface ConfigSchema {
  properties: Record<string, SchemaProperty>;
  required?: string[];
  /** The sections' order (each property names its own). */
  sections?: string[];
}

export type CurveGroup = Schemas["CurveGroupOut"];
export type Curves = Schemas["CurvesOut"];
export type TableCell = Schemas["TableCellOut"];
export type ResultsTable = Schemas["ResultsTableOut"];
export type Interval = Schemas["IntervalOut"];
/** GET /api/compare: method A minus method B, paired on shared episodes (points). */
export type Comparison = Schemas["ComparisonOut"];
export type Family = Schemas["FamilyOut"];


/** GET /api/sweeps/{id}: a sweep's runs scored on one metric, per swept value the points and
 * their mean with its 95 % Student-t interval (backend/sweep_view.py). */
export type SweepView = Schemas["SweepViewOut"];
export type SweepField = Schemas["SweepFieldOut"];
export type SweepValue = Schemas["SweepValueOut"];
export type SweepRun = Schemas["SweepRunOut"];
export type SweepSummary = Schemas["SweepSummaryOut"];
export type SweepPreset = Schemas["SweepPresetOut"];
