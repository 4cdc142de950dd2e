import { describe, expect, it } from "vitest";
import { SseClient, type EventSourceLike, type SseState, type Timers } from "../src/sse";

class FakeSource implements EventSourceLike {
  readyState = 0;
  onopen: ((ev: Event) => void) | null = null;
  onerror: ((ev: Event) => void) | null = null;
  closed = false;
  listeners = new Map<string, ((ev: MessageEvent) => void)[]>();
  constructor(readonly url: string) {}
  addEventListener(type: string, fn: (ev: MessageEvent) => void) {
    this.listeners.set(type, [...(this.listeners.get(type) ?? []), fn]);
  }
  close() {
    this.closed = true;
    this.readyState = 2;
  }
  // --- test controls
  open() {
    this.readyState = 1;
    this.onopen?.(new Event("open"));
  }
  emit(type: string, data: unknown, lastEventId = "") {
    for (const fn of this.listeners.get(type) ?? []) fn({ data: JSON.stringify(data), lastEventId } as MessageEvent);
  }
  /** A dropped connection the browser retries itself (readyState CONNECTING). */
  drop() {
    this.readyState = 0;
    this.onerror?.(new Event("error"));
  }
  /** An HTTP error: the browser gives up (readyState CLOSED). */
  fail() {
    this.readyState = 2;
    this.onerror?.(new Event("error"));
  }
}

function setup() {
  const sources: FakeSource[] = [];
  const states: SseState[] = [];
  const pending: { fn: () => void; ms: number }[] = [];
  const timers: Timers = {
    setTimeout: (fn, ms) => {
      const t = { fn, ms };
      pending.push(t);
      return t;
    },
    clearTimeout: (t) => {
      const i = pending.indexOf(t as (typeof pending)[number]);
      if (i >= 0) pending.splice(i, 1);
    },
  };
  const received: unknown[] = [];
  const client = new SseClient({
    url: "/api/runs/1/events",
    events: { points: (d) => received.push(d), end: () => client.close() },
    onState: (s) => states.push(s),
    factory: (url) => {
      const s = new FakeSource(url);
      sources.push(s);
      return s;
    },
    timers,
    backoffMs: (attempt) => 100 * 2 ** attempt,
  });
  const tick = () => pending.splice(0).forEach((t) => t.fn());
  return { client, sources, states, pending, received, tick };
}

describe("SseClient", () => {
  it("starts connecting and opens", () => {
    const { client, sources, states } = setup();
    expect(client.state).toBe("connecting");
    expect(sources).toHaveLength(1);
    expect(sources[0].url).toBe("/api/runs/1/events");
    sources[0].open();
    expect(client.state).toBe("open");
    expect(states).toEqual(["open"]);
  });

  it("parses events and tracks the last event id", () => {
    const { client, sources, received } = setup();
    sources[0].open();
    sources[0].emit("points", [{ key: "a", update: 1, env_steps: 2, value: 3 }], "5.0.running");
    sources[0].emit("points", [], "");
    expect(received).toEqual([[{ key: "a", update: 1, env_steps: 2, value: 3 }], []]);
    // An event without an id keeps the cursor.
    expect(client.lastEventId).toBe("5.0.running");
  });

  it("reports reconnecting while the browser retries, and open again after", () => {
    const { client, sources, states } = setup();
    sources[0].open();
    sources[0].drop();
    expect(client.state).toBe("reconnecting");
    expect(client.drops).toBe(1);
    // The browser reuses the same EventSource (sending Last-Event-ID): no new one.
    expect(sources).toHaveLength(1);
    sources[0].open();
    expect(states).toEqual(["open", "reconnecting", "open"]);
  });

  it("re-opens a stream the browser gave up on, with backoff", () => {
    const { client, sources, states, pending, tick } = setup();
    sources[0].open();
    sources[0].fail();
    expect(client.state).toBe("reconnecting");
    expect(sources[0].closed).toBe(true);
    expect(pending.map((p) => p.ms)).toEqual([100]);
    tick();
    expect(sources).toHaveLength(2);
    sources[1].fail(); // still down: the next wait is longer
    expect(pending.map((p) => p.ms)).toEqual([200]);
    tick();
    sources[2].open();
    expect(client.state).toBe("open");
    expect(states).toEqual(["open", "reconnecting", "open"]);
    // Once open, the backoff starts over.
    sources[2].fail();
    expect(pending.map((p) => p.ms)).toEqual([100]);
  });

  it("treats the first event as proof of an open stream", () => {
    const { client, sources } = setup();
    sources[0].emit("points", []);
    expect(client.state).toBe("open");
  });

  it("ignores events from a replaced source", () => {
    const { sources, received, tick } = setup();
    sources[0].open();
    sources[0].fail();
    tick();
    sources[0].emit("points", ["stale"]);
    sources[1].emit("points", ["fresh"]);
    expect(received).toEqual([["fresh"]]);
  });

  it("closes for good: no reconnect, state closed", () => {
    const { client, sources, states, pending } = setup();
    sources[0].open();
    sources[0].fail();
    client.close();
    expect(pending).toHaveLength(0);
    expect(client.state).toBe("closed");
    expect(states).toEqual(["open", "reconnecting", "closed"]);
  });

  it("closes on an event handler's request (a run stream's end)", () => {
    const { client, sources } = setup();
    sources[0].open();
    sources[0].emit("end", { status: "finished" });
    expect(client.state).toBe("closed");
    expect(sources[0].closed).toBe(true);
    sources[0].onerror?.(new Event("error")); // what EventSource would do after the server hangs up
    expect(client.state).toBe("closed");
  });
});
