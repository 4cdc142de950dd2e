// @vitest-environment happy-dom
// Run health on the dashboard: the toasts of run and sweep events, and the stalled badge.
import { describe, expect, it } from "vitest";
import { noticeHash, showToast } from "../src/notices";
import { stalledBadge } from "../src/stalled";
import type { Notice } from "../src/types";

function notice(over: Partial<Notice> = {}): Notice {
  return {
    id: 7, subject: "run", subject_id: 12, event: "failed", run_id: 12, sweep_id: null, name: "primary seed=2",
    text: "Run 12 'primary seed=2' failed (RuntimeError: boom); best val SPL 0.412", best_val_spl: 0.412,
    path: "/#/run/12", at: "2026-12-24T23:00:00Z", delivery: "off", ...over,
  };
}

function fakeTimers() {
  const pending: (() => void)[] = [];
  return { timers: { setTimeout: (fn: () => void) => pending.push(fn) } as unknown as typeof globalThis, pending };
}

describe("toasts", () => {
  it("say what happened with a link to the page, newest first, at most four", () => {
    const box = document.createElement("div");
    const { timers, pending } = fakeTimers();
    for (let i = 1; i <= 5; i++) showToast(box, notice({ id: i, subject_id: i, path: `/#/run/${i}` }), timers);
    expect(box.children.length).toBe(4);
    const first = box.children[0] as HTMLElement;
    expect(first.dataset.notice).toBe("5");
    expect(first.textContent).toContain("Run #5 failed");
    expect(first.querySelector("a")!.getAttribute("href")).toBe("#/run/5");
    expect(pending.length).toBe(0); // a failure stays until closed
    (first.querySelector(".notice-close") as HTMLButtonElement).click();
    expect(box.children.length).toBe(3);
  });

  it("let a finished run's go by themselves; a sweep links to the runs", () => {
    const box = document.createElement("div");
    const { timers, pending } = fakeTimers();
    const toast = showToast(box, notice({ event: "finished", subject: "sweep", subject_id: 3, path: "/#/runs?group=sweep" }), timers);
    expect(toast.className).toContain("notice-finished");
    expect(toast.textContent).toContain("Sweep #3 finished");
    expect(noticeHash(notice({ path: "/#/runs?group=sweep" }))).toBe("#/runs?group=sweep");
    expect(pending.length).toBe(1);
    pending[0]();
    expect(box.children.length).toBe(0);
  });
});

describe("the stalled badge", () => {
  it("shows on a running run with a stall mark only", () => {
    expect(stalledBadge({ status: "running", stalled_at: "2026-12-24T23:00:00+00:00", update: 3 })!.textContent).toBe("stalled");
    expect(stalledBadge({ status: "running", stalled_at: null, update: 3 })).toBeNull();
    expect(stalledBadge({ status: "failed", stalled_at: "2026-12-24T23:00:00+00:00", update: 3 })).toBeNull();
  });
});
