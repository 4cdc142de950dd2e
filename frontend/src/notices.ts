// Run and sweep events (finished, failed, stalled) as toasts, and as desktop notifications
// once the user allowed them. They come from GET /api/notifications/events, a stream like the
// others (sse.ts): a dropped connection resumes after the last event it got, and a page opened
// later is told of what happens from then on, not of the past.
import { clear, h } from "./dom";
import { SseClient } from "./sse";
import type { Notice } from "./types";

const SHOWN_MS = 15_000; // a failure or a stall stays until it is closed
const MOST = 4; // toasts on screen at once: the oldest go first

function title(n: Notice): string {
  const what = n.subject === "sweep" ? `Sweep #${n.subject_id}` : `Run #${n.subject_id}`;
  return `${what} ${n.event}`;
}

/** The dashboard's hash of a notice's page ("/#/run/12" -> "#/run/12"). */
export function noticeHash(n: Notice): string {
  const at = n.path.indexOf("#");
  return at >= 0 ? n.path.slice(at) : "#/runs";
}

export function showToast(box: HTMLElement, n: Notice, timers = globalThis): HTMLElement {
  const close = () => toast.remove();
  const toast = h(
    "div",
    { class: `notice notice-${n.event}`, role: n.event === "finished" ? "status" : "alert", "data-notice": n.id },
    h("div", { class: "notice-head" }, h("strong", {}, title(n)), h("button", { class: "notice-close", "aria-label": "close", onclick: close }, "×")),
    h("div", { class: "notice-text" }, n.text),
    h("a", { href: noticeHash(n), onclick: close }, n.subject === "sweep" ? "Open the runs" : "Open the run"),
  );
  box.prepend(toast);
  while (box.children.length > MOST) box.lastElementChild?.remove();
  if (n.event === "finished") timers.setTimeout(close, SHOWN_MS);
  return toast;
}

function desktop(n: Notice): void {
  if (!("Notification" in window) || Notification.permission !== "granted") return;
  // One tag per event: several open tabs make one desktop notification, not one each.
  let d: Notification;
  try {
    d = new Notification(`AVNav Lab: ${title(n)}`, { body: n.text, tag: `avnav-notice-${n.id}` });
  } catch {
    return; // a browser that shows them only from a service worker (Android): the toast says it
  }
  d.onclick = () => {
    window.focus();
    location.hash = noticeHash(n);
    d.close();
  };
}

// The browser asks the user only after a click of theirs (asking on load is refused, and rude).
function renderAlertsButton(slot: HTMLElement): void {
  clear(slot);
  if (!("Notification" in window)) return;
  const permission = Notification.permission;
  if (permission === "granted") {
    slot.append(h("span", { class: "alerts-state", title: "finished, failed and stalled runs show as desktop notifications" }, "Desktop alerts on"));
  } else if (permission === "default") {
    slot.append(
      h(
        "button",
        {
          id: "desktop-alerts",
          class: "btn btn-small alerts-btn",
          title: "tell me on the desktop when a run or sweep finishes, fails or stalls",
          onclick: () => void Notification.requestPermission().then(() => renderAlertsButton(slot)),
        },
        "Desktop alerts",
      ),
    );
  }
}

export function startNotices(): SseClient {
  const box = h("div", { id: "notices", class: "notices", "aria-live": "polite" });
  document.body.append(box);
  const slot = h("span", { id: "alerts-slot" });
  document.querySelector(".topbar nav")?.after(slot);
  renderAlertsButton(slot);
  return new SseClient({
    url: "/api/notifications/events",
    events: {
      // Where "from now on" starts; marked on the box for tests (and for the curious).
      head: (data: { id: number }) => {
        box.dataset.since = String(data.id);
      },
      notice: (n: Notice) => {
        showToast(box, n);
        desktop(n);
      },
    },
  });
}
