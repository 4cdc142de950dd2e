// Server-sent events with reconnect tracking, around the browser's EventSource.
//
// While the browser retries by itself (readyState CONNECTING after an error) it resends the
// last event id as Last-Event-ID, so a run stream resumes exactly where it stopped. When it
// gives up (readyState CLOSED: an HTTP error such as 503 while the database is down) we open a
// new EventSource after a backoff; that one cannot carry Last-Event-ID (EventSource takes no
// headers), so the server replays from the start. Every consumer here is idempotent for that:
// points merge by (key, update), episodes by id, and the run list starts with a full snapshot.

export type SseState = "connecting" | "open" | "reconnecting" | "closed";

/** What we use of EventSource (so tests can inject a fake). */
export interface EventSourceLike {
  readonly readyState: number;
  onopen: ((this: any, ev: Event) => any) | null;
  onerror: ((this: any, ev: Event) => any) | null;
  addEventListener(type: string, listener: (ev: MessageEvent) => void): void;
  close(): void;
}

export type EventSourceFactory = (url: string) => EventSourceLike;

const CONNECTING = 0;
const CLOSED = 2;

export interface Timers {
  setTimeout(fn: () => void, ms: number): unknown;
  clearTimeout(handle: unknown): void;
}

export interface SseOptions {
  url: string;
  /** Handlers per event name; `data` is the parsed JSON. */
  events: Record<string, (data: any, ev: MessageEvent) => void>;
  onState?: (state: SseState, client: SseClient) => void;
  factory?: EventSourceFactory;
  timers?: Timers;
  /** Delay before re-opening a stream the browser gave up on. */
  backoffMs?: (attempt: number) => number;
}

const defaultFactory: EventSourceFactory = (url) => new EventSource(url);
const defaultTimers: Timers = {
  setTimeout: (fn, ms) => globalThis.setTimeout(fn, ms),
  clearTimeout: (h) => globalThis.clearTimeout(h as ReturnType<typeof setTimeout>),
};

export const defaultBackoff = (attempt: number): number => Math.min(30_000, 1000 * 2 ** Math.min(attempt, 5));

export class SseClient {
  state: SseState = "connecting";
  /** The id of the last event received (a run stream's cursor `<point>.<episode>.<status>`). */
  lastEventId = "";
  /** How many times an open connection was lost. */
  drops = 0;
  private source: EventSourceLike | null = null;
  private retryTimer: unknown = null;
  private attempt = 0;
  private readonly factory: EventSourceFactory;
  private readonly timers: Timers;
  private readonly backoff: (attempt: number) => number;

  constructor(private readonly options: SseOptions) {
    this.factory = options.factory ?? defaultFactory;
    this.timers = options.timers ?? defaultTimers;
    this.backoff = options.backoffMs ?? defaultBackoff;
    this.open();
  }

  /** Stops for good: no more events, no reconnect. */
  close(): void {
    if (this.retryTimer !== null) this.timers.clearTimeout(this.retryTimer);
    this.retryTimer = null;
    this.source?.close();
    this.source = null;
    this.setState("closed");
  }

  private open(): void {
    const source = this.factory(this.options.url);
    this.source = source;
    source.onopen = () => {
      if (this.source !== source) return;
      this.attempt = 0;
      this.setState("open");
    };
    source.onerror = () => {
      if (this.source !== source || this.state === "closed") return;
      if (this.state === "open") this.drops++;
      if (source.readyState === CLOSED) {
        // The browser will not retry this one: open a fresh stream later.
        source.close();
        this.source = null;
        this.scheduleReopen();
      }
      // CONNECTING: the browser retries by itself, with Last-Event-ID.
      if (source.readyState === CONNECTING || source.readyState === CLOSED) this.setState("reconnecting");
    };
    for (const [name, handler] of Object.entries(this.options.events)) {
      source.addEventListener(name, (ev: MessageEvent) => {
        if (this.source !== source) return;
        if (ev.lastEventId) this.lastEventId = ev.lastEventId;
        // An event proves the stream is up even where onopen was missed.
        if (this.state !== "open") {
          this.attempt = 0;
          this.setState("open");
        }
        let data: unknown;
        try {
          data = typeof ev.data === "string" && ev.data !== "" ? JSON.parse(ev.data) : ev.data;
        } catch {
          console.warn(`sse: ${name} event with non-JSON data`, ev.data);
          return;
        }
        handler(data, ev);
      });
    }
  }

  private scheduleReopen(): void {
    const delay = this.backoff(this.attempt++);
    this.retryTimer = this.timers.setTimeout(() => {
      this.retryTimer = null;
      if (this.state !== "closed") this.open();
    }, delay);
  }

  private setState(state: SseState): void {
    if (state === this.state) return;
    this.state = state;
    this.options.onState?.(state, this);
  }
}
