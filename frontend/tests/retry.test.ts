// @vitest-environment happy-dom
import { afterEach, describe, expect, it, vi } from "vitest";
import { ApiError } from "../src/api";
import { errorBox, retryDelay } from "../src/dom";

afterEach(() => {
  vi.useRealTimers();
  document.body.replaceChildren();
});

describe("error boxes", () => {
  it("back off 2, 4, 8, 16, then 30 s", () => {
    expect([0, 1, 2, 3, 4, 5, 9].map(retryDelay)).toEqual([2, 2, 4, 8, 16, 30, 30]);
  });

  it("retry by themselves while the server is away, and say when", () => {
    vi.useFakeTimers();
    const retry = vi.fn();
    const box = errorBox(new ApiError(0, "the API cannot be reached"), retry);
    document.body.append(box);
    expect(box.textContent).toContain("Retrying in 2 s");
    vi.advanceTimersByTime(1000);
    expect(box.textContent).toContain("Retrying in 1 s");
    expect(retry).not.toHaveBeenCalled();
    vi.advanceTimersByTime(1000);
    expect(retry).toHaveBeenCalledTimes(1);
    vi.advanceTimersByTime(60_000);
    expect(retry).toHaveBeenCalledTimes(1); // once: the retry makes a new box if it fails
  });

  it("do not retry a real error, nor once the page has moved on", () => {
    vi.useFakeTimers();
    const retry = vi.fn();
    document.body.append(errorBox(new ApiError(422, "seed: not an integer"), retry));
    errorBox(new ApiError(503, "the database cannot be reached"), retry); // never shown
    vi.advanceTimersByTime(60_000);
    expect(retry).not.toHaveBeenCalled();
    expect(document.body.textContent).not.toContain("Retrying");
  });
});
