// A tiny element builder: the pages are plain DOM, this keeps them readable.
import { ApiError, connectionFailures } from "./api";

type Child = Node | string | number | null | undefined | false;
type Attrs = Record<string, string | number | boolean | null | undefined | EventListener>;

export function h<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  attrs: Attrs = {},
  ...children: (Child | Child[])[]
): HTMLElementTagNameMap[K] {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") {
      el.addEventListener(k.slice(2).toLowerCase(), v as EventListener);
    } else if (k === "class") {
      el.className = String(v);
    } else if (k === "text") {
      el.textContent = String(v);
    } else if (k in el && (k === "value" || k === "checked" || k === "disabled" || k === "selected" || k === "hidden")) {
      (el as any)[k] = v;
    } else {
      el.setAttribute(k, v === true ? "" : String(v));
    }
  }
  append(el, children);
  return el;
}

export function append(el: Node, children: (Child | Child[])[]): void {
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.appendChild(typeof c === "object" ? c : document.createTextNode(String(c)));
  }
}

const SVG_NS = "http://www.w3.org/2000/svg";

export function svg<K extends keyof SVGElementTagNameMap>(
  tag: K,
  attrs: Record<string, string | number | null | undefined> = {},
  ...children: (SVGElement | null | undefined)[]
): SVGElementTagNameMap[K] {
  const el = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== null && v !== undefined) el.setAttribute(k, String(v));
  for (const c of children) if (c) el.appendChild(c);
  return el;
}

export function clear(el: Element): void {
  while (el.firstChild) el.removeChild(el.firstChild);
}

/** The three states every data view has besides its content. */
export function loading(text = "Loading…"): HTMLElement {
  return h("div", { class: "state state-loading", role: "status" }, h("span", { class: "spinner" }), text);
}

export function empty(...children: (Child | Child[])[]): HTMLElement {
  return h("div", { class: "state state-empty" }, ...children);
}

/** Seconds before retrying a load that found no server, after `failures` such requests in a
 * row: 2, 4, 8, 16, then every 30 s. */
export function retryDelay(failures: number): number {
  return Math.min(30, 2 ** Math.max(1, failures));
}

/** The server is away or restarting (no answer, or a proxy's 502-504): worth retrying alone. */
function transient(err: unknown): boolean {
  return err instanceof ApiError && [0, 502, 503, 504].includes(err.status);
}

/** What went wrong, with a Retry button; when the server was away, it also retries by itself
 * with back-off until it answers, so a tab left open recovers when the server returns. */
export function errorBox(err: unknown, retry?: () => void): HTMLElement {
  const note = h("span", { class: "retry-note" });
  let timer: ReturnType<typeof setInterval> | null = null;
  const stop = () => {
    if (timer) clearInterval(timer);
    timer = null;
  };
  const again = () => {
    stop();
    retry?.();
  };
  const box = h(
    "div",
    { class: "state state-error", role: "alert" },
    h("strong", {}, "Error: "),
    errorText(err),
    " ",
    note,
    retry ? h("button", { class: "btn btn-small", onclick: again }, "Retry") : null,
  );
  if (retry && transient(err)) {
    let left = retryDelay(connectionFailures());
    note.textContent = `Retrying in ${left} s…`;
    timer = setInterval(() => {
      if (!box.isConnected) return stop(); // the page moved on
      left -= 1;
      if (left > 0) note.textContent = `Retrying in ${left} s…`;
      else again();
    }, 1000);
  }
  return box;
}

export function errorText(err: unknown): string {
  if (err instanceof Error) return err.message;
  return String(err);
}

export function debounce<A extends unknown[]>(fn: (...args: A) => void, ms: number): ((...args: A) => void) & { cancel(): void } {
  let timer: ReturnType<typeof setTimeout> | null = null;
  const wrapped = (...args: A) => {
    if (timer) clearTimeout(timer);
    timer = setTimeout(() => {
      timer = null;
      fn(...args);
    }, ms);
  };
  wrapped.cancel = () => {
    if (timer) clearTimeout(timer);
    timer = null;
  };
  return wrapped;
}

/** A download button for one export of the API (`name.fmt` from `href`). */
export function exportLink(name: string, fmt: string, href: string, text = fmt.toUpperCase()): HTMLAnchorElement {
  return h("a", { class: "export btn btn-small", "data-name": name, "data-format": fmt, download: `${name}.${fmt}`, href }, text);
}
