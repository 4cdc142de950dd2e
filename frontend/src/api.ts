// The HTTP API client: one function per endpoint the dashboard uses (docs/API.md).
import type {
  Axis,
  Band,
  Comparison,
  Family,
  ConfigSchema,
  Curves,
  Episode,
  EpisodePage,
  Evaluation,
  FloorPlan,
  Health,
  Metrics,
  MetricCatalog,
  Preset,
  Problem,
  Queue,
  ResultsTable,
  RunBatch,
  RunDetail,
  RunLog,
  RunPage,
  ShippedImport,
  ShippedStudy,
  SweepOut,
  SweepPreset,
  SweepSummary,
  SweepView,
} from "./types";

let failures = 0;

/** Requests in a row that found no server (0 once one answers): error boxes back off by it. */
export function connectionFailures(): number {
  return failures;
}

/** A 4xx/5xx answer, with the per-field problems of a 422 when the API gave them. */
export class ApiError extends Error {
  constructor(
    readonly status: number,
    readonly detail: string,
    readonly problems: Problem[] = [],
  ) {
    super(detail || `HTTP ${status}`);
  }
}

const TOKEN_KEY = "avnav-token";

// With AVNAV_TOKEN set on the server, mutating calls need it; the user pastes it once.
export function getToken(): string {
  try {
    return localStorage.getItem(TOKEN_KEY) ?? "";
  } catch {
    return "";
  }
}

export function setToken(token: string): void {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    /* private mode: the token lasts for this page only */
  }
}

type Scalar = string | number | boolean | null | undefined;
/** A query's parameters; a list is the parameter once per item (`key=a&key=b`). */
type Query = Record<string, Scalar | readonly string[]>;

export function withQuery(path: string, query: Query = {}): string {
  const params = new URLSearchParams();
  for (const [k, v] of Object.entries(query)) {
    if (Array.isArray(v)) for (const item of v.filter((x) => x !== "")) params.append(k, item);
    else if (v !== undefined && v !== null && v !== "") params.set(k, String(v));
  }
  // Commas and slashes are fine in a query: "runs=1,2&keys=val/spl" reads better in links.
  const text = params.toString().replace(/%2C/gi, ",").replace(/%2F/gi, "/");
  return text ? `${path}?${text}` : path;
}

async function request<T>(method: string, path: string, body?: unknown, signal?: AbortSignal): Promise<T> {
  const headers: Record<string, string> = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  // Changes carry this header too (a DELETE has no JSON body): no HTML form can send it.
  if (method !== "GET") headers["X-AVNav-Client"] = "dashboard";
  const token = getToken();
  if (token && method !== "GET") headers.Authorization = `Bearer ${token}`;
  let response: Response;
  try {
    response = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      signal,
    });
  } catch (err) {
    if ((err as Error).name === "AbortError") throw err;
    failures += 1;
    throw new ApiError(0, "the API cannot be reached. Is AVNav Lab running? Start it with avnav up (or make run in its checkout).");
  }
  failures = 0;
  const text = await response.text();
  let data: unknown = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = text;
    }
  }
  if (!response.ok) {
    const obj = (data ?? {}) as { detail?: unknown; problems?: Problem[] };
    const detail = typeof obj.detail === "string" ? obj.detail : typeof data === "string" ? data : response.statusText;
    throw new ApiError(response.status, detail, Array.isArray(obj.problems) ? obj.problems : []);
  }
  return data as T;
}

const get = <T>(path: string, query?: Query, signal?: AbortSignal) => request<T>("GET", withQuery(path, query), undefined, signal);
const post = <T>(path: string, body: unknown) => request<T>("POST", path, body);

/** ``load()`` once per ``key`` while it succeeds (a failure is forgotten, so it is tried again). */
export function memoized<T>(cache: Map<string, Promise<unknown>>, key: string, load: () => Promise<T>): Promise<T> {
  let p = cache.get(key) as Promise<T> | undefined;
  if (!p) {
    p = load();
    cache.set(key, p);
    p.catch(() => cache.delete(key));
  }
  return p;
}

// The schema, the presets and a scene's floor plan never change while the server runs.
const unchanging = new Map<string, Promise<unknown>>();
const once = <T>(path: string) => memoized(unchanging, path, () => get<T>(path));

export const api = {
  health: () => get<Health>("/api/health"),
  queue: (signal?: AbortSignal) => get<Queue>("/api/queue", undefined, signal),
  configSchema: () => once<ConfigSchema>("/api/config/schema"),
  presets: () => once<Preset[]>("/api/presets"),
  metricCatalog: () => once<MetricCatalog>("/api/metrics"),

  listRuns: (query: Query, signal?: AbortSignal) => get<RunPage>("/api/runs", query, signal),
  run: (id: number) => get<RunDetail>(`/api/runs/${id}`),
  runBatch: (ids: number[], results = true) => get<RunBatch>("/api/runs/batch", { ids: ids.join(","), results: results ? undefined : "false" }),
  evaluations: (id: number, split: "val" | "test") => get<Evaluation[]>(`/api/runs/${id}/evaluations`, { split }),
  createRuns: (body: unknown) => post<{ ids: number[]; count: number; sweep_id: number | null }>("/api/runs", body),
  sweep: (body: unknown) => post<SweepOut>("/api/sweeps", body),
  sweeps: () => get<SweepSummary[]>("/api/sweeps"),
  sweepPresets: () => once<SweepPreset[]>("/api/sweeps/presets"),
  sweepView: (id: number, metric: string) => get<SweepView>(`/api/sweeps/${id}`, { metric }),
  cancel: (id: number) => post<RunDetail>(`/api/runs/${id}/cancel`, {}),
  /** `config`: what the resume changes (e.g. a smaller lr after the run diverged). */
  resume: (id: number, config: Record<string, number> = {}) => post<RunDetail>(`/api/runs/${id}/resume`, { config }),
  archive: (id: number, undo = false) => post<RunDetail>(withQuery(`/api/runs/${id}/archive`, { undo: undo || undefined }), {}),
  patchRun: (id: number, body: { tags?: string[]; notes?: string }) => request<RunDetail>("PATCH", `/api/runs/${id}`, body),
  deleteRun: (id: number) => request<{ deleted: number; run_folder_removed: string | null }>("DELETE", withQuery(`/api/runs/${id}`, { confirm: id })),

  runLog: (id: number, offset: number) => get<RunLog>(`/api/runs/${id}/log`, { offset }),
  metricKeys: (id: number) => get<string[]>(`/api/runs/${id}/metrics/keys`),
  metrics: (id: number, keys: string[], axis: Axis = "update", maxPoints = 2000) =>
    // `key` once per key: a key may hold a comma or a space (a script's, an imported log's).
    get<Metrics>(`/api/runs/${id}/metrics`, { key: keys, axis, max_points: maxPoints }),

  episodes: (id: number, query: Query) => get<EpisodePage>(`/api/runs/${id}/episodes`, query),
  floorPlan: (id: number, scene: string) => once<FloorPlan>(`/api/runs/${id}/scenes/${encodeURIComponent(scene)}/plan`),
  compareEpisode: (runs: number[], episodeId: string, split: string, sounds: string) =>
    get<Record<string, Episode | null>>("/api/episodes/compare", {
      runs: runs.join(","),
      episode_id: episodeId,
      split,
      sounds,
    }),

  curves: (runs: number[], key: string, axis: Axis, band: Band) =>
    get<Curves>("/api/aggregate/curves", { runs: runs.join(","), key, axis, band, grid: "measured" }),
  table: (runs: number[], split: string, blank?: "audio" | "visual") =>
    get<ResultsTable>("/api/aggregate/table", { runs: runs.join(","), split, blank }),
  compare: (a: number[], b: number[], metric: string, split: string, margin: number) =>
    get<Comparison>("/api/compare", { a: a.join(","), b: b.join(","), metric, split, margin }),
  family: (a: number[], bs: number[][], metric: string, split: string, margin: number) =>
    get<Family>("/api/compare/family", { a: a.join(","), b: bs.map((b) => b.join(",")).join(";"), metric, split, margin }),

  shipped: () => get<ShippedStudy[]>("/api/shipped"),
  importShipped: (name: string) => post<ShippedImport>(`/api/shipped/${encodeURIComponent(name)}/import`, {}),

  viewer: () => get<{ port: number; view: string }>("/api/viewer"),
  viewerShow: (body: { view: string; runs: number[]; episode_id: string; split: string; sounds: string }) =>
    post<unknown>("/api/viewer/show", body),
  openRerun: (id: number) => post<{ url: string }>(`/api/runs/${id}/rerun`, {}),
};

export const urls = {
  recording: (id: number) => `/api/runs/${id}/recording.rrd`,
  figure: (name: "curves" | "betas" | "trajectories", fmt: string, query: Query) =>
    withQuery(`/api/export/figures/${name}.${fmt}`, query),
  table: (name: "results" | "probe-audio" | "probe-visual", fmt: string, query: Query) =>
    withQuery(`/api/export/tables/${name}.${fmt}`, query),
  /** A sweep's figure (pdf, svg, png) or its points and means (csv). */
  sweepFigure: (fmt: string, query: Query) => withQuery(`/api/export/figures/sweep.${fmt}`, query),
  /** The paired verdict: its forest plot (pdf, svg, png, csv) or its LaTeX table (tex). */
  paired: (fmt: string, query: Query) =>
    withQuery(fmt === "tex" ? "/api/export/tables/paired.tex" : `/api/export/figures/paired.${fmt}`, query),
};

/** An episode's video (mp4 with its sound; gif or webp silent), rendered by the server. */
export function videoUrl(runId: number, rowId: number, fmt: "mp4" | "gif" | "webp", query: Query = {}): string {
  return withQuery(`/api/runs/${runId}/episodes/${rowId}/video.${fmt}`, query);
}

/** A GET of a file as a Blob, reporting the bytes received (and the total when the server
 * says it) as they arrive; a 4xx/5xx is an ApiError with the API's detail. */
export async function fetchBlob(path: string, onBytes?: (received: number, total: number | null) => void, signal?: AbortSignal): Promise<Blob> {
  let response: Response;
  try {
    response = await fetch(path, { signal });
  } catch (err) {
    if ((err as Error).name === "AbortError") throw err;
    throw new ApiError(0, "the API cannot be reached. Is AVNav Lab running?");
  }
  if (!response.ok) {
    const text = await response.text();
    let detail = response.statusText;
    try {
      const obj = JSON.parse(text) as { detail?: unknown };
      if (typeof obj.detail === "string") detail = obj.detail;
    } catch {
      if (text) detail = text;
    }
    throw new ApiError(response.status, detail);
  }
  const total = Number(response.headers.get("content-length")) || null;
  if (!response.body) return response.blob();
  const reader = response.body.getReader();
  const chunks: Uint8Array[] = [];
  let received = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    received += value.length;
    onBytes?.(received, total);
  }
  return new Blob(chunks as BlobPart[], { type: response.headers.get("content-type") ?? "" });
}

/** Runs `fn` over `items` with at most `limit` requests in flight (lists of many runs). */
export async function mapLimit<T, R>(items: T[], limit: number, fn: (item: T) => Promise<R>): Promise<R[]> {
  const out: R[] = new Array(items.length);
  let next = 0;
  const workers = Array.from({ length: Math.min(limit, items.length) }, async () => {
    while (next < items.length) {
      const i = next++;
      out[i] = await fn(items[i]);
    }
  });
  await Promise.all(workers);
  return out;
}
