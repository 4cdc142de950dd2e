// The global banners: no worker and a database that cannot be written (from /api/health), and a
// live stream that is down.
import { api, getToken, setToken } from "./api";
import { h, clear } from "./dom";
import type { SseClient, SseState } from "./sse";

const HEALTH_EVERY_MS = 5_000;
const down = new Set<SseClient>();

function connectionBanner(): HTMLElement | null {
  return document.getElementById("banner-connection");
}

/** onState callback for every SseClient: the banner shows while any of them is reconnecting. */
export function reportConnection(state: SseState, client: SseClient): void {
  if (state === "reconnecting") down.add(client);
  else down.delete(client); // open, or closed on purpose (page left, stream ended)
  const el = connectionBanner();
  if (el) el.hidden = down.size === 0;
}

let healthTimer: ReturnType<typeof setInterval> | null = null;

export function startHealthWatch(): void {
  const check = async () => {
    const banner = document.getElementById("banner-worker");
    try {
      const health = await api.health();
      if (banner) banner.hidden = health.workers.length > 0;
      renderDegraded(health.status === "degraded" ? (health.reason ?? "the database cannot be written") : null);
      renderToken(health.token_required);
    } catch {
      // The API is unreachable: say nothing about workers (the pages show the error).
      if (banner) banner.hidden = true;
    }
  };
  void check();
  healthTimer ??= setInterval(check, HEALTH_EVERY_MS);
}

// Runs fail while the database cannot be written (a full disk): say so on every page, with why.
function renderDegraded(reason: string | null): void {
  const banner = document.getElementById("banner-health");
  if (!banner) return;
  banner.hidden = reason === null;
  banner.textContent = reason === null ? "" : `The server cannot store results: ${reason}. Runs fail until it can.`;
}

let tokenShown = false;

// Only servers started with AVNAV_TOKEN ask for it; it is sent with every change.
function renderToken(required: boolean): void {
  const slot = document.getElementById("topbar-extra");
  if (!slot || tokenShown === required) return;
  tokenShown = required;
  clear(slot);
  if (!required) return;
  const input = h("input", {
    type: "password",
    id: "api-token",
    placeholder: "API token",
    "aria-label": "API token (AVNAV_TOKEN)",
    value: getToken(),
    onchange: (e: Event) => setToken((e.target as HTMLInputElement).value.trim()),
  });
  slot.appendChild(h("label", { class: "token" }, "Token ", input));
}
