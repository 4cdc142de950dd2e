// The viser 3D viewer, embedded: GET /api/viewer says its port, POST /api/viewer/show draws
// in this panel's own view (the key GET /api/viewer issued it), which no other tab shares.
import { api, ApiError } from "./api";
import { clear, empty, errorBox, errorText, h, loading } from "./dom";
import type { Episode } from "./types";
import type { Panel } from "./panel";

export interface ViewerPanel extends Panel {
  show(runId: number, ep: Episode, baseline: number | null): void;
}

export function viewerPanel(root: HTMLElement): ViewerPanel {
  let view = ""; // this panel's view key, issued by the server with its port
  let disposed = false;
  let enabled = false;
  const status = h("div", { class: "field-hint viewer-status" });
  root.append(loading("Looking for the 3D viewer…"));

  api
    .viewer()
    .then((info) => {
      if (disposed) return;
      const port = info.port;
      view = info.view;
      enabled = true;
      clear(root);
      // viser listens on the API's host: embed it under the name the browser used for us. Its
      // websocket URL carries this panel's view key (the viewer admits no other): what it
      // shows is this tab's own, and only a caller with the key (this page) chooses it.
      const server = `ws://${location.hostname}:${port}/view/${view}`;
      const src = `http://${location.hostname}:${port}/?websocket=${encodeURIComponent(server)}`;
      root.append(
        h("iframe", { id: "viser", src, title: "viser 3D viewer", loading: "lazy", allow: "fullscreen" }),
        h("div", { class: "viewer-foot" }, status, h("a", { href: src, target: "_blank", rel: "noopener" }, "open in a new tab ↗")),
      );
      status.textContent = "Open an episode to draw it (with the baseline's, when one is chosen).";
    })
    .catch((err) => {
      if (disposed) return;
      clear(root);
      root.append(err instanceof ApiError && err.status === 404 ? empty("3D viewer is off") : errorBox(err));
    });

  return {
    show(runId, ep, baseline) {
      if (!enabled || (ep.split !== "val" && ep.split !== "test")) return;
      const runs = baseline === null ? [runId] : [runId, baseline];
      status.textContent = `Drawing episode ${ep.episode_id}…`;
      api
        .viewerShow({ view, runs, episode_id: ep.episode_id, split: ep.split, sounds: ep.sounds })
        .then(() => {
          if (!disposed) status.textContent = `Showing episode ${ep.episode_id} (${ep.split}/${ep.sounds}) of run${runs.length > 1 ? "s" : ""} ${runs.map((r) => `#${r}`).join(" and ")}.`;
        })
        .catch((err) => {
          if (!disposed) status.textContent = `The viewer could not draw it: ${errorText(err)}`;
        });
    },
    destroy() {
      disposed = true;
    },
  };
}
