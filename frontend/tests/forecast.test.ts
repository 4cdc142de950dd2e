import { describe, expect, it } from "vitest";
import { clock, doneIn, queuedEta, queueSummary, sweepEstimateText } from "../src/forecast";
import type { Queue, RunForecast, SweepEstimate } from "../src/types";

const run = (id: number, fields: Partial<RunForecast> = {}): RunForecast => ({
  id,
  status: "queued",
  expected_seconds: 5841,
  expected_from: 4,
  expected_projected: false,
  starts_in_seconds: 5400,
  done_in_seconds: 11241,
  ...fields,
});
// Thursday 24 December 2026, 04:00 on the machine's clock (the texts give local times).
const NOW = new Date(2026, 11, 24, 4, 0);
const queue = (runs: RunForecast[], slots = 1, fields: Partial<Queue> = {}): Queue => ({ slots, runs, done_in_seconds: 11241, work_seconds: 11241, ...fields });

describe("a queued run's ETA", () => {
  it("says when it should be done, when it starts and what it is timed by", () => {
    const eta = queuedEta(run(16), NOW);
    expect(eta.text).toBe("~3h 7m");
    expect(eta.tip).toBe("done about 07:07 today: it starts in ~1h 30m; it should take ~1h 37m: the median of 4 finished runs of its length (as many updates, envs and evaluations; any fusion, seed or sound split)");
    expect(queuedEta(run(2, { expected_from: 1, starts_in_seconds: 0, done_in_seconds: 60, expected_seconds: 60 }), NOW).tip).toBe(
      "done about 04:01 today: it starts as soon as a worker takes it; it should take ~1m 0s: 1 finished run of its length (as many updates, envs and evaluations; any fusion, seed or sound split)",
    );
  });
  it("is timed by a run of its length still training when none has finished", () => {
    const eta = queuedEta(run(5, { expected_projected: true, expected_from: 1 }), NOW);
    expect(eta.text).toBe("~3h 7m");
    expect(eta.tip).toBe(
      "done about 07:07 today: it starts in ~1h 30m; it should take ~1h 37m: what 1 run of its length still training projects from its time so far and its ETA (as many updates, envs and evaluations; any fusion, seed or sound split); no finished run here did the same work yet",
    );
  });
  it("is a dash, with why, when nothing can time it or no worker will take it", () => {
    const unknown = queuedEta(run(3, { expected_seconds: null, expected_from: 0, done_in_seconds: null }));
    expect(unknown).toEqual({ text: "—", tip: "it starts in ~1h 30m; no finished run here did the same work, so there is nothing to time it by" });
    expect(queuedEta(run(4, { starts_in_seconds: null, done_in_seconds: null })).tip).toMatch(/^it starts when a worker is free to take it; it should take ~1h 37m/);
    expect(queuedEta(undefined)).toEqual({ text: "—", tip: "" });
  });
});

describe("the clock", () => {
  it("names the day as a person would", () => {
    expect(clock(0, NOW)).toBe("04:00 today");
    expect(clock(21 * 3600, NOW)).toBe("01:00 tomorrow");
    expect(clock(3 * 86400, NOW)).toBe("Sun 04:00");
    expect(clock(30 * 86400 + 600, NOW)).toBe("2027-01-23 04:10"); // a date after a week
  });
});

describe("the queue's line", () => {
  it("counts the queued runs and says when all are done, on how many slots", () => {
    const running = run(15, { status: "running", starts_in_seconds: 0, done_in_seconds: 5400 });
    expect(queueSummary(queue([running, run(16)]), NOW)).toBe("1 queued · all done in ~3h 7m (about 07:07 today) on 1 worker slot");
    expect(queueSummary(queue([running, run(16), run(17)], 2, { done_in_seconds: null }))).toBe("2 queued on 2 worker slots · some have no finished run of their length to time them by");
    expect(queueSummary(queue([run(16)], 0, { done_in_seconds: null, work_seconds: 7200 }))).toBe("1 queued (~2h 0m of running) · no worker is alive to take them");
    expect(queueSummary(queue([running]))).toBe(""); // nothing waits
  });
  it("gives a group of runs the end of its last one", () => {
    const q = queue([run(15, { status: "running", done_in_seconds: 100 }), run(16), run(17, { done_in_seconds: null })]);
    expect(doneIn(q, [15, 16])).toBe(11241);
    expect(doneIn(q, [15, 17])).toBeNull();
    expect(doneIn(q, [1, 2])).toBeNull(); // none of them running or queued
    expect(doneIn(null, [15])).toBeNull();
  });
});

describe("a sweep's estimate before it is queued", () => {
  const est = (fields: Partial<SweepEstimate> = {}): SweepEstimate => ({
    timed: 6, shortest_seconds: 5820, longest_seconds: 5820, timed_from: 5, projected: false, work_seconds: 6 * 5820,
    ahead: 9, slots: 1, done_in_seconds: 6 * 5820 + 50000, ...fields,
  });
  it("says what each run should take, from what, and when all are done after the queue ahead", () => {
    expect(sweepEstimateText(est(), 6, NOW)).toBe(
      "Measured here: ~1h 37m per run (the median of 5 finished runs of its length), ~9h 42m for all 6 · all done in ~23h 35m (about 03:35 tomorrow), after 9 runs ahead, on 1 worker slot.",
    );
    expect(sweepEstimateText(est({ timed: 1, timed_from: 1, work_seconds: 5820, ahead: 0, done_in_seconds: 5820 }), 1, NOW)).toBe(
      "Measured here: ~1h 37m per run (1 finished run of its length) · all done in ~1h 37m (about 05:37 today), on 1 worker slot.",
    );
  });
  it("says when its runs are timed by runs still training (their ETA), none having finished", () => {
    expect(sweepEstimateText(est({ projected: true, timed_from: 1 }), 6, NOW)).toBe(
      "Measured here (or projected from the runs still training): ~1h 37m per run (1 finished or running run of its length), ~9h 42m for all 6 · all done in ~23h 35m (about 03:35 tomorrow), after 9 runs ahead, on 1 worker slot.",
    );
  });
  it("says which runs it could not time, and when no worker will take them", () => {
    expect(sweepEstimateText(est({ timed: 4, shortest_seconds: 600, work_seconds: null, done_in_seconds: null }), 6, NOW)).toBe(
      "Measured here for 4 of 6 runs: ~10m 0s to 1h 37m each (the median of 5 or more finished runs of their length; the others have none yet).",
    );
    expect(sweepEstimateText(est({ slots: 0, done_in_seconds: null }), 6, NOW)).toMatch(/for all 6 · no worker is alive to take them \(9 ahead\)\.$/);
    expect(sweepEstimateText(est({ timed: 0, shortest_seconds: null, longest_seconds: null }), 6, NOW)).toBeNull();
  });
});
