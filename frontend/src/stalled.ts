// The "stalled" badge of a running run that has stopped moving (backend/stalls.py): its worker
// marks it and clears the mark when it moves again; the run list and the run page show it.
import { h } from "./dom";

export function stalledBadge(run: { status: string; stalled_at?: string | null; update: number }, id?: string): HTMLElement | null {
  if (run.status !== "running" || !run.stalled_at) return null;
  const since = new Date(run.stalled_at);
  const when = Number.isNaN(since.getTime()) ? run.stalled_at : since.toLocaleTimeString();
  return h(
    "span",
    { id, class: "badge badge-stalled", title: `no progress since ${when} (update ${run.update}); it clears when the run moves again, and a run stalled too long is restarted from its checkpoint` },
    "stalled",
  );
}
