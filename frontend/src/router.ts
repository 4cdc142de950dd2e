// Hash routes: #/runs?status=running&tag=x, #/launch, #/run/<id> (also #/runs/<id>, as the
// API's /api/runs/<id> and the sweeps' #/sweeps/<id> read), #/compare?runs=1,2,3, #/sweeps,
// #/sweeps/<id>?metric=val_spl.

export type Route =
  | { page: "runs"; params: URLSearchParams }
  | { page: "launch" }
  | { page: "run"; id: number }
  | { page: "compare"; runs: number[]; params: URLSearchParams }
  | { page: "sweeps" }
  | { page: "sweep"; id: number; params: URLSearchParams }
  | { page: "notfound"; hash: string };

export function parseRoute(hash: string): Route {
  const raw = hash.replace(/^#/, "");
  const [path, query = ""] = raw.split("?", 2);
  const params = new URLSearchParams(query);
  const parts = path.split("/").filter(Boolean);
  if (parts.length === 0 || (parts[0] === "runs" && parts.length === 1)) return { page: "runs", params };
  if (parts[0] === "launch" && parts.length === 1) return { page: "launch" };
  if ((parts[0] === "run" || parts[0] === "runs") && parts.length === 2 && /^\d+$/.test(parts[1])) return { page: "run", id: Number(parts[1]) };
  if (parts[0] === "compare" && parts.length === 1) return { page: "compare", runs: parseIds(params.get("runs") ?? ""), params };
  if (parts[0] === "sweeps" && parts.length === 1) return { page: "sweeps" };
  if (parts[0] === "sweeps" && parts.length === 2 && /^\d+$/.test(parts[1])) return { page: "sweep", id: Number(parts[1]), params };
  return { page: "notfound", hash };
}

export function parseIds(text: string): number[] {
  const ids = text
    .split(",")
    .map((s) => s.trim())
    .filter((s) => /^\d+$/.test(s))
    .map(Number);
  return [...new Set(ids)];
}

export function compareHash(ids: number[]): string {
  return `#/compare?runs=${ids.join(",")}`;
}

export function sweepHash(id: number, metric?: string): string {
  return metric && metric !== "test_spl" ? `#/sweeps/${id}?metric=${metric}` : `#/sweeps/${id}`;
}
