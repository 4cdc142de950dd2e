// The run's log: what its training processes wrote (phases, a summary every 30 s, each
// evaluation, checkpoints, warnings, tracebacks), followed while the run is live.
import { api } from "./api";
import { clear, empty, errorBox, h } from "./dom";
import type { Panel } from "./panel";

const POLL_MS = 2000;
const KEEP_CHARS = 256 * 1024; // a page-long log is enough; older lines stay in the file

export function logPanel(runId: number, root: HTMLElement, isLive: () => boolean): Panel {
  let disposed = false;
  let end = -1; // the tail first, then what came after it
  let timer: ReturnType<typeof setTimeout> | null = null;
  let lastLook = false; // a run that just ended: one more read for its last lines
  const pre = h("pre", { id: "run-log", class: "run-log", tabindex: 0, "aria-label": "run log" });
  const note = h("div", { class: "field-hint" });
  root.append(pre, note);

  async function poll(): Promise<void> {
    try {
      const log = await api.runLog(runId, end);
      if (disposed) return;
      if (!log.exists) {
        clear(root);
        root.append(empty("No log here: the run was imported, or no worker of this server has started it."));
        return;
      }
      const atBottom = pre.scrollTop + pre.clientHeight >= pre.scrollHeight - 4;
      if (log.text) pre.textContent = ((pre.textContent ?? "") + log.text).slice(-KEEP_CHARS);
      if (atBottom) pre.scrollTop = pre.scrollHeight;
      if (end < 0 && log.start > 0) note.textContent = "The last 64 KiB; the whole log is worker.log in the run folder.";
      end = log.end;
    } catch (err) {
      if (disposed) return;
      clear(root);
      root.append(errorBox(err, () => {
        clear(root);
        root.append(pre, note);
        void poll();
      }));
      return;
    }
    if (isLive() || !lastLook) {
      lastLook ||= !isLive();
      timer = setTimeout(() => void poll(), POLL_MS);
    }
  }

  void poll();
  return {
    destroy() {
      disposed = true;
      if (timer) clearTimeout(timer);
    },
  };
}
