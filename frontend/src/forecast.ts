// The queue's forecast (GET /api/queue, backend/forecast.py) in words: a queued run's ETA cell
// and the line over the run list that says when the whole queue is done.
import { duration, int } from "./format";
import type { Queue, RunForecast, SweepEstimate } from "./types";

const DAYS = ["Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat"];

/** The local time ``seconds`` after ``now``: "18:35 today", "07:40 tomorrow", "Sat 09:10" within a week, "2027-01-23 09:10" after (as `avnav runs` writes it). */
export function clock(seconds: number, now: Date = new Date()): string {
  const then = new Date(now.getTime() + seconds * 1000);
  const pad = (n: number) => String(n).padStart(2, "0");
  const hm = `${pad(then.getHours())}:${pad(then.getMinutes())}`;
  const midnight = (d: Date) => new Date(d.getFullYear(), d.getMonth(), d.getDate()).getTime();
  const days = Math.round((midnight(then) - midnight(now)) / 86_400_000);
  if (days === 0) return `${hm} today`;
  if (days === 1) return `${hm} tomorrow`;
  return days < 7 ? `${DAYS[then.getDay()]} ${hm}` : `${then.getFullYear()}-${pad(then.getMonth() + 1)}-${pad(then.getDate())} ${hm}`;
}

/** How long a queued run should take, and from what: "it should take ~1h 37m: the median of 4 finished runs of its length …". */
export function expectedText(run: RunForecast): string {
  if (run.expected_seconds === null) return "no finished run here did the same work, so there is nothing to time it by";
  const same = "(as many updates, envs and evaluations; any fusion, seed or sound split)";
  if (run.expected_projected) {
    const runs = run.expected_from === 1 ? "1 run of its length still training projects" : `${run.expected_from} runs of its length still training project (the median)`;
    return `it should take ~${duration(run.expected_seconds)}: what ${runs} from its time so far and its ETA ${same}; no finished run here did the same work yet`;
  }
  const runs = run.expected_from === 1 ? "1 finished run" : `the median of ${run.expected_from} finished runs`;
  return `it should take ~${duration(run.expected_seconds)}: ${runs} of its length ${same}`;
}

/** A queued run's ETA cell: when it should be done (from now), and its tooltip. */
export function queuedEta(run: RunForecast | undefined, now: Date = new Date()): { text: string; tip: string } {
  if (!run) return { text: "—", tip: "" };
  const expected = expectedText(run);
  if (run.starts_in_seconds === null) {
    return { text: "—", tip: `it starts when a worker is free to take it; ${expected}` };
  }
  const starts = run.starts_in_seconds < 1 ? "it starts as soon as a worker takes it" : `it starts in ~${duration(run.starts_in_seconds)}`;
  if (run.done_in_seconds === null) return { text: "—", tip: `${starts}; ${expected}` };
  return { text: `~${duration(run.done_in_seconds)}`, tip: `done about ${clock(run.done_in_seconds, now)}: ${starts}; ${expected}` };
}

/** The line over the run list: "9 queued · all done in ~16h 25m (about 07:40 tomorrow) on 1 worker slot" (empty: none queued). */
export function queueSummary(queue: Queue, now: Date = new Date()): string {
  const queued = queue.runs.filter((r) => r.status === "queued").length;
  if (!queued) return "";
  const runs = `${queued} queued`;
  if (!queue.slots) {
    const work = queue.work_seconds === null ? "" : ` (~${duration(queue.work_seconds)} of running)`;
    return `${runs}${work} · no worker is alive to take them`;
  }
  const slots = `${queue.slots} worker slot${queue.slots === 1 ? "" : "s"}`;
  if (queue.done_in_seconds === null) return `${runs} on ${slots} · some have no finished run of their length to time them by`;
  return `${runs} · all done in ~${duration(queue.done_in_seconds)} (about ${clock(queue.done_in_seconds, now)}) on ${slots}`;
}

/** When the last of ``ids`` that is running or queued should be done; null if unknown or none is. */
export function doneIn(queue: Queue | null, ids: number[]): number | null {
  if (!queue) return null;
  const mine = queue.runs.filter((r) => ids.includes(r.id));
  if (!mine.length || mine.some((r) => r.done_in_seconds === null)) return null;
  return Math.max(...mine.map((r) => r.done_in_seconds as number));
}

/**
 * A sweep's dry run, in words, before it is queued: "Measured here: ~1h 37m per run (the median of
 * 5 finished runs of its length), ~9h 42m for all 6 · all done in ~19h 20m (about 23:40 today),
 * after 9 runs ahead, on 1 worker slot". Null when none of its runs can be timed.
 */
export function sweepEstimateText(e: SweepEstimate, planned: number, now: Date = new Date()): string | null {
  if (!e.timed || e.shortest_seconds === null || e.longest_seconds === null) return null;
  const each =
    Math.round(e.shortest_seconds) === Math.round(e.longest_seconds) ? `~${duration(e.longest_seconds)}` : `~${duration(e.shortest_seconds)} to ${duration(e.longest_seconds)}`;
  const from = e.timed_from === 1 ? "1 finished run" : `the median of ${e.timed_from}${each.includes(" to ") ? " or more" : ""} finished runs`;
  let text = e.timed === planned ? `Measured here: ${each} per run (${from} of its length)` : `Measured here for ${int(e.timed)} of ${int(planned)} runs: ${each} each (${from} of their length; the others have none yet)`;
  // A work no finished run did is timed by the runs of it still training (their ETA).
  if (e.projected) text = text.replace("Measured here", "Measured here (or projected from the runs still training)").replace(/finished runs?/, (m) => `finished or running run${m.endsWith("s") ? "s" : ""}`);
  if (planned > 1 && e.work_seconds !== null) text += `, ~${duration(e.work_seconds)} for all ${int(planned)}`;
  const ahead = e.ahead ? `, after ${int(e.ahead)} run${e.ahead === 1 ? "" : "s"} ahead` : "";
  if (!e.slots) return `${text} · no worker is alive to take them${ahead ? ` (${int(e.ahead)} ahead)` : ""}.`;
  if (e.done_in_seconds === null) return `${text}.`;
  const slots = `${e.slots} worker slot${e.slots === 1 ? "" : "s"}`;
  return `${text} · all done in ~${duration(e.done_in_seconds)} (about ${clock(e.done_in_seconds, now)})${ahead}, on ${slots}.`;
}
