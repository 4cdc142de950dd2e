// One run: header, live curves, modality weights, evaluation episodes with their trajectories,
// the 3D viewer and the Rerun recording. A run trained elsewhere (a client script, an import)
// shows what it has: its curves always, the rest only once it logged it.
import { stalledBadge } from "../stalled";
import { api, ApiError, urls } from "../api";
import { reportConnection } from "../banners";
import { append, clear, empty, errorBox, errorText, h, loading } from "../dom";
import { queuedEta } from "../forecast";
import { isExternal, SOURCE_TEXT, sourceBadge, xAxisLabels, xLabelFor } from "../external";
import { date, duration, int, meanPm, num, pct } from "../format";
import { episodesPanel, type EpisodesPanel } from "../episodes";
import { runCharts, type RunCharts } from "../run-charts";
import { sweepHash } from "../router";
import { SseClient } from "../sse";
import { TERMINAL, type Episode, type LivePoint, type MetricCatalog, type RunForecast, type RunDetail, type RunProgress, type RunSummary } from "../types";
import { logPanel } from "../log-panel";
import type { Panel } from "../panel";
import { notesPanel } from "../run-notes";
import { systemPanel, type SystemPanel } from "../system-panel";
import { valPanel, type ValPanel } from "../val-panel";
import { viewerPanel, type ViewerPanel } from "../viewer";

export function mountRun(root: HTMLElement, id: number): () => void {
  let disposed = false;
  let stream: SseClient | null = null;
  let charts: RunCharts | null = null;
  let episodes: EpisodesPanel | null = null;
  let viewer: ViewerPanel | null = null;
  let val: ValPanel | null = null;
  let log: Panel | null = null;
  let system: SystemPanel | null = null;
  let run: RunDetail | null = null;
  let catalog: MetricCatalog | null = null;
  let ahead: RunForecast | undefined; // a queued run's place in the queue's forecast
  root.append(loading(`Loading run ${id}…`));

  const start = async () => {
    try {
      [run, catalog] = await Promise.all([api.run(id), api.metricCatalog()]);
    } catch (err) {
      if (disposed) return;
      clear(root);
      root.append(
        err instanceof ApiError && err.status === 404
          ? empty(`Run ${id} does not exist. `, h("a", { href: "#/runs" }, "Back to the runs"))
          : errorBox(err, () => {
              clear(root);
              root.append(loading(`Loading run ${id}…`));
              void start();
            }),
      );
      return;
    }
    if (disposed) return;
    build(run, catalog);
  };

  function build(r: RunDetail, metrics: MetricCatalog): void {
    clear(root);
    const header = h("div", { class: "run-header card" });
    const chartGrid = h("div", { class: "run-panels" });
    const betas = h("div", { id: "chart-betas", class: "chart-card chart-betas" });
    const episodesBox = h("div", {});
    const valBox = h("div", { id: "val-panel" });
    const viewerBox = h("div", {});
    const logBox = h("div", {});
    const systemBox = h("div", {});
    const fusion = String(r.config.fusion ?? r.fusion);
    const betaInit = r.learns_betas && typeof r.config.beta_init === "number" ? (r.config.beta_init as number) : null;
    const external = isExternal(r);

    if (!r.learns_betas && !external) {
      // The method's label may already name the fusion ("AV-Nav (concat)"): say it once.
      const method = r.method.includes(fusion) ? r.method : `${r.method} (${fusion})`;
      betas.append(empty(`Only CRFN's fusion controller learns modality weights; this run uses ${method}.`));
    }
    const notes = notesPanel(r, (fresh) => {
      if (disposed || !run) return;
      run = { ...run, tags: fresh.tags, notes: fresh.notes };
      renderHeader(header, run);
    });
    // A run trained elsewhere: the weights, val checks and episodes appear once it logged
    // them; it has no 3D view (no scene here to walk) and no log (its script keeps its own).
    const betasCard = h(
      "section",
      { class: "card", id: "betas-card", hidden: external },
      h("h2", {}, "Modality weights (β_v, β_a)"),
      betas,
      betaInit !== null ? h("div", { class: "field-hint" }, `Dashed: the initial value (beta_init = ${betaInit}).`) : null,
    );
    const valCard = h("section", { class: "card", id: "val-card", hidden: external }, h("h2", {}, "Validation: SPL, SR, SNA per check"), valBox);
    const episodesCard = h("section", { class: "card", id: "episodes-card", hidden: external }, h("h2", {}, "Evaluation episodes"), episodesBox);
    // Shown once the run sampled its system metrics (or recorded its machine): imports have none.
    const systemCard = h("section", { class: "card", id: "system-card", hidden: true }, h("h2", {}, "System"), systemBox);
    append(root, [
      header,
      h("section", { class: "card" }, h("details", { class: "notes-card", open: r.tags.length > 0 || r.notes !== "" }, h("summary", {}, "Tags and notes"), notes)),
      h("section", { class: "card" }, h("h2", {}, external ? "Curves" : "Training"), chartGrid),
      betasCard,
      valCard,
      episodesCard,
      systemCard,
      external ? null : h("section", { class: "card" }, h("h2", {}, "3D viewer"), viewerBox),
      external ? null : h("section", { class: "card" }, h("h2", {}, "Log"), logBox),
    ]);
    renderHeader(header, r);
    if (r.status === "queued") {
      // Asked once: the forecast of a run that has not started moves slowly.
      api
        .queue()
        .then((q) => {
          ahead = q.runs.find((x) => x.id === r.id);
          if (!disposed && run?.status === "queued") renderHeader(header, run);
        })
        .catch(() => undefined); // its ETA stays "—"
    }

    const xAxis = xAxisLabels(r.config);
    charts = runCharts(
      r.id,
      chartGrid,
      betas,
      {
        betaInit,
        betas: !external && betaInit !== null,
        external: external ? { source: r.source, xAxis, onBetas: () => (betasCard.hidden = false) } : undefined,
      },
      metrics,
    );
    if (!external) {
      viewer = viewerPanel(viewerBox);
      log = logPanel(r.id, logBox, () => !disposed && run !== null && !TERMINAL.includes(run.status));
    }
    val = valPanel(r.id, valBox, {
      onRows: (n) => {
        if (n > 0) valCard.hidden = false;
      },
      // Drawn from val/spl when no val episodes are stored: its x, as the run logged it.
      xLabel: external ? xLabelFor("val/spl", r.source, xAxis) : "update",
      external,
    });
    system = systemPanel(r, systemBox, metrics, () => (systemCard.hidden = false));
    episodes = episodesPanel(r, episodesBox, (ep: Episode, baseline: number | null) => viewer?.show(r.id, ep, baseline));
    if (external) {
      // Shown once the run has an episode (asked now; the stream tells of later ones).
      api
        .episodes(r.id, { limit: 1 })
        .then((page) => {
          if (!disposed && page.total > 0) episodesCard.hidden = false;
        })
        .catch(() => (episodesCard.hidden = false)); // the panel itself says what failed
    }

    // The series first, then the stream from their cursor: only newer points (of every key,
    // so that a panel added later is live too) and new episodes (evaluations and training
    // samples) come (a long run's history is not sent twice). A stopped run logs nothing more:
    // no stream for it.
    void charts.load().then(
      (cursor) => !disposed && !TERMINAL.includes(r.status) && openStream(r, cursor),
      () => !disposed && !TERMINAL.includes(r.status) && openStream(r, null),
    );
  }

  function openStream(r: RunDetail, cursor: string | null): void {
    const query = new URLSearchParams({ episodes: "all" }); // training samples are live too
    if (cursor) query.set("after", cursor);
    stream = new SseClient({
      url: `/api/runs/${r.id}/events?${query}`,
      events: {
        status: (data: RunSummary) => {
          if (!run) return;
          run = { ...run, ...data };
          const header = root.querySelector<HTMLElement>(".run-header");
          if (header) renderHeader(header, run);
        },
        progress: (data: RunProgress) => advance(data),
        points: (data: LivePoint[]) => {
          charts?.addPoints(data);
          system?.addPoints(data);
        },
        episode: (data: Episode) => {
          const card = root.querySelector<HTMLElement>("#episodes-card");
          if (card) card.hidden = false;
          episodes?.onLiveEpisode(data);
          if (data.split === "val") val?.refresh();
        },
        end: () => {
          // Everything is sent; without closing, EventSource would reconnect forever.
          stream?.close();
          api
            .run(r.id)
            .then((fresh) => {
              if (disposed) return;
              run = fresh;
              const header = root.querySelector<HTMLElement>(".run-header");
              if (header) renderHeader(header, fresh);
            })
            .catch(() => undefined); // the header keeps the stream's last status
        },
      },
      onState: reportConnection,
    });
  }

  // The stream sends `status` when the status changes and `progress` (update, frames, fps and
  // the trainer's ETA) after each update: the header is redrawn at most once a second.
  let headerTimer: ReturnType<typeof setTimeout> | null = null;
  function advance(progress: RunProgress): void {
    if (!run) return;
    run = { ...run, ...progress };
    headerTimer ??= setTimeout(() => {
      headerTimer = null;
      const header = root.querySelector<HTMLElement>(".run-header");
      if (header && run && !disposed) renderHeader(header, run);
    }, 1000);
  }

  function renderHeader(el: HTMLElement, r: RunDetail): void {
    clear(el);
    const progress = Math.max(0, Math.min(1, r.progress || 0));
    const left = r.eta_seconds;
    // A button's answer (the run as it is now) redraws the header, if the page is still open.
    const refresh = (fresh: RunDetail) => {
      if (!disposed) {
        run = fresh;
        renderHeader(el, fresh);
      }
    };
    const cancelBtn =
      r.status === "queued" || r.status === "running"
        ? h(
            "button",
            {
              class: "btn btn-danger",
              id: "cancel-run",
              disabled: r.cancel_requested,
              onclick: async (e: Event) => {
                const btn = e.currentTarget as HTMLButtonElement;
                btn.disabled = true;
                btn.textContent = "Cancelling…";
                try {
                  refresh(await api.cancel(r.id));
                } catch (err) {
                  btn.disabled = false;
                  btn.textContent = "Cancel";
                  el.append(h("div", { class: "state state-error" }, errorText(err)));
                }
              },
            },
            r.cancel_requested ? "Cancelling…" : "Cancel",
          )
        : null;
    // What a run that has ended can do: train on (failed / cancelled), hide, or go for good.
    const act = (id: string, label: string, action: () => Promise<unknown>, danger = false) =>
      h(
        "button",
        {
          class: danger ? "btn btn-danger" : "btn",
          id,
          onclick: async (e: Event) => {
            const btn = e.currentTarget as HTMLButtonElement;
            btn.disabled = true;
            try {
              await action();
            } catch (err) {
              el.append(h("div", { class: "state state-error" }, errorText(err)));
            }
            btn.disabled = false;
          },
        },
        label,
      );
    const ended = TERMINAL.includes(r.status);
    const external = isExternal(r);
    const resumeLr = h("input", {
      id: "resume-lr",
      class: "resume-lr",
      type: "number",
      min: "0",
      step: "any",
      placeholder: `lr ${r.config.lr ?? ""}`,
      "aria-label": "learning rate for the resume (empty: the run's)",
      title: "resume with this learning rate (empty: the run's own)",
    }) as HTMLInputElement;
    const resumeChanges = (): Record<string, number> => (resumeLr.value.trim() ? { lr: Number(resumeLr.value) } : {});
    const lifecycle = [
      // Only runs trained here resume (the API refuses the others with a 409).
      !external && (r.status === "failed" || r.status === "cancelled")
        ? act("resume-run", "Resume", async () => refresh(await api.resume(r.id, resumeChanges())))
        : null,
      // A run that diverged (a NaN loss) is resumed from its last good checkpoint, often with
      // a smaller learning rate: empty keeps the run's own.
      !external && (r.status === "failed" || r.status === "cancelled") ? resumeLr : null,
      ended ? act("archive-run", r.archived_at ? "Unarchive" : "Archive", async () => refresh(await api.archive(r.id, !!r.archived_at))) : null,
      ended
        ? act(
            "delete-run",
            "Delete…",
            async () => {
              if (!window.confirm(`Delete run #${r.id} for good: its curves, episodes, checkpoints and run folder? (Archive only hides it.)`)) return;
              await api.deleteRun(r.id);
              location.hash = "#/runs";
            },
            true,
          )
        : null,
    ];
    const download = h(
      "a",
      {
        id: "download-rrd",
        class: "btn" + (r.has_recording ? "" : " disabled"),
        href: r.has_recording ? urls.recording(r.id) : null,
        download: r.has_recording ? `run${r.id}.rrd` : null,
        "aria-disabled": r.has_recording ? null : "true",
        title: r.has_recording ? "the Rerun recording (open with `rerun FILE`)" : "this run has no recording yet",
      },
      "Download .rrd",
    );
    const rerun = h(
      "button",
      {
        id: "open-rerun",
        class: "btn",
        disabled: !r.has_recording,
        title: r.has_recording ? "serve the recording in the Rerun web viewer (on the server's 127.0.0.1)" : "this run has no recording yet",
        onclick: () => void openRerun(el, r.id),
      },
      "Open in Rerun",
    );
    append(el, [
      h(
        "div",
        { class: "run-title" },
        h("h1", {}, `#${r.id} ${r.name || ""}`),
        h("span", { id: "run-status", class: `badge status-${r.status}`, "data-status": r.status }, r.status),
        stalledBadge(r, "run-stalled"),
        r.cancel_requested && !ended ? h("span", { class: "muted" }, "cancel requested") : null,
        r.archived_at ? h("span", { id: "run-archived", class: "badge", title: "hidden from the run list" }, "archived") : null,
        external ? sourceBadge(r.source, "run-source") : null,
        h("div", { class: "spacer" }),
        cancelBtn,
        ...lifecycle,
        // A run trained elsewhere has a recording only if one was made here (none so far).
        external && !r.has_recording ? null : download,
        external && !r.has_recording ? null : rerun,
        h("a", { class: "btn", href: `#/compare?runs=${r.id}` }, "Compare…"),
      ),
      external
        ? // Its script alone knows how long it trains: how far it got, in its own steps.
          h("div", { id: "run-steps", class: "run-steps muted" }, `${SOURCE_TEXT[r.source]} · last step logged: ${int(r.update)}`)
        : h(
            "div",
            { class: `progress progress-large progress-${r.status}`, role: "progressbar", "aria-valuenow": Math.round(progress * 100), "aria-valuemin": 0, "aria-valuemax": 100 },
            h("div", { class: "progress-fill", style: `width:${(progress * 100).toFixed(1)}%` }),
            h("span", { class: "progress-text" }, `${(progress * 100).toFixed(1)}% · update ${int(r.update)} / ${int(r.num_updates)} · ${int(r.env_steps)} frames`),
          ),
      r.status === "running" && r.phase ? h("div", { id: "run-phase", class: "run-phase" }, `Now: ${r.phase}`) : null,
      h(
        "dl",
        { class: "meta" },
        external ? meta("source", SOURCE_TEXT[r.source]) : null,
        external ? meta("method", r.method) : null,
        // A run trained elsewhere: only what its config says (no beta_init, visual, preset...).
        !external || r.fusion ? meta("fusion", r.fusion || "—") : null,
        external ? null : meta("beta_init", r.learns_betas ? String(r.config.beta_init) : "—"),
        meta("dataset", r.dataset || "—"),
        meta("sounds", r.sounds || "—"),
        external ? null : meta("visual", String(r.config.visual ?? "—")),
        // A run trained elsewhere has a seed only if its config says one.
        meta("seed", external && typeof r.config.seed !== "number" ? "—" : String(r.seed)),
        external ? null : meta("preset", r.preset ?? "—"),
        r.sweep_id === null ? null : sweepMeta(r.sweep_id),
        external ? null : meta("fps", num(r.fps, 0)),
        // The trainer's ETA: the updates, val checks and final evaluation still to do at the
        // rates it measured ("—" until it has measured them).
        // A queued run's: when it should be done, after the runs ahead of it (GET /api/queue).
        external ? null : r.status === "queued" ? metaTip("ETA", queuedEta(ahead)) : meta("ETA", r.status !== "running" ? "—" : duration(left)),
        external && r.best_val_spl === null ? null : meta("best val SPL / SR / SNA", `${pct(r.best_val_spl)} / ${pct(r.best_val_sr)} / ${pct(r.best_val_sna)}`),
        meta(
          "test SPL / SR / SNA",
          r.result
            ? `${resultCell(r.result.spl, r.result.spl_ci95)} / ${resultCell(r.result.success, r.result.success_ci95)} / ${resultCell(r.result.sna, r.result.sna_ci95)} ` +
                // (a run trained elsewhere may not say which checkpoint its episodes are of)
                `(${external || r.result.checkpoint === null ? "" : `update ${r.result.checkpoint}, `}${r.result.episodes} episodes × ${r.result.draws} draw${r.result.draws === 1 ? "" : "s"})`
            : external
              ? "— (no test episodes logged)"
              : "— (at the end: the best val checkpoint on the test episodes)",
        ),
        meta("created", date(r.created_at)),
        meta("finished", date(r.finished_at)),
        external && !r.worker_id ? null : meta(external ? "logged by" : "worker", r.worker_id ?? "—"),
        meta("tags", r.tags.join(", ") || "—"),
      ),
      r.error ? h("details", { class: "run-error", open: true }, h("summary", {}, "Error"), h("pre", {}, r.error)) : null,
    ]);
  }

  async function openRerun(el: HTMLElement, runId: number): Promise<void> {
    // Opened now, in the click, so that popup blockers allow it; pointed at the URL later.
    const win = window.open("", "_blank");
    // Until the viewer answers (and while Rerun then loads its viewer and the recording), the
    // tab says what is happening instead of a blank page or Rerun's "No data".
    if (win) {
      win.document.title = `Rerun: run ${runId}`;
      win.document.body.innerHTML =
        `<p style="font: 16px system-ui, sans-serif; margin: 40px">Starting the Rerun viewer for run ${runId}… ` +
        "Rerun then loads its viewer and the recording, which takes a few seconds.</p>";
    }
    try {
      const { url } = await api.openRerun(runId);
      if (win) win.location.href = url;
      else window.open(url, "_blank");
    } catch (err) {
      win?.close();
      el.append(h("div", { class: "state state-error" }, `Open in Rerun: ${errorText(err)}`));
    }
  }

  void start();
  return () => {
    disposed = true;
    if (headerTimer) clearTimeout(headerTimer);
    stream?.close();
    charts?.destroy();
    episodes?.destroy();
    viewer?.destroy();
    val?.destroy();
    log?.destroy();
    system?.destroy();
  };
}

function meta(label: string, value: string): HTMLElement {
  // A div around each dt/dd pair keeps label and value together in the grid.
  return h("div", { class: "meta-item" }, h("dt", {}, label), h("dd", {}, value));
}

/** The run's sweep, linked to its page (the metric against the swept fields). */
function sweepMeta(id: number): HTMLElement {
  return h("div", { class: "meta-item" }, h("dt", {}, "sweep"), h("dd", {}, h("a", { href: sweepHash(id), id: "run-sweep-link" }, `#${id}`)));
}

function metaTip(label: string, value: { text: string; tip: string }): HTMLElement {
  const item = meta(label, value.tip && value.text === "—" ? "— (waiting)" : value.text);
  item.title = value.tip;
  return item;
}

function resultCell(mean: number | null, half: number | null): string {
  const text = meanPm(mean, half);
  return text === "—" ? text : `${text} %`;
}
