// The opened evaluation episode: its top-down view with a time slider, the depth frame,
// spectrogram and binaural audio of the chosen step, and the same episode walked by another run.
import { api, fetchBlob, urls, videoUrl } from "./api";
import { append, clear, empty, errorBox, exportLink, h, loading } from "./dom";
import { isExternal } from "./external";
import { int, num, pct } from "./format";
import type { Panel } from "./panel";
import { mapExtent, trajectoryView, type TrajectoryView } from "./trajectory";
import type { Episode, RunDetail, RunSummary } from "./types";

export interface EpisodeDetail extends Panel {
  open(ep: Episode): void;
}

export function episodeDetail(
  run: RunDetail,
  detail: HTMLElement,
  onShow: (ep: Episode, baseline: number | null) => void,
): EpisodeDetail {
  let disposed = false;
  let opened: Episode | null = null;
  let baseline: number | null = null;
  let views: TrajectoryView[] = [];
  let compareSeq = 0;
  let showHeat = false; // the heat map of visits, on every map, kept from episode to episode
  // A run trained elsewhere has no scene here to re-create frames and sounds from.
  const recreatable = !isExternal(run);
  detail.append(empty("Click an episode to see its trajectory."));

  const baselineSel = h("select", {
    id: "baseline",
    "aria-label": "compare with run",
    onchange: () => {
      baseline = baselineSel.value ? Number(baselineSel.value) : null;
      resetVideo();
      if (opened) {
        void showCompare(opened);
        onShow(opened, baseline);
      }
    },
  });
  baselineSel.append(h("option", { value: "" }, "— choose a run —"));
  const compareBox = h("div", { id: "compare-episode", class: "compare-episode" });
  const slider = h("input", { id: "time-slider", type: "range", min: 0, max: 0, value: 0, step: 1, "aria-label": "time step" });
  const stepLabel = h("div", { id: "step-label", class: "step-label" });
  // What the agent saw and heard at the chosen step, re-created by the simulator on request.
  const frame = h("img", { id: "frame", class: "step-frame", alt: "depth frame and spectrogram at this step" }) as HTMLImageElement;
  const frameNote = h("div", { class: "field-hint" });
  let frameTimer: ReturnType<typeof setTimeout> | null = null;
  frame.addEventListener("error", () => {
    frame.hidden = true;
    frameNote.textContent = "No frame for this step (sampled training episodes are not re-created).";
  });
  frame.addEventListener("load", () => {
    frame.hidden = false;
    frameNote.textContent = "Depth (left; brighter = farther) · spectrogram, left ear and right ear (low frequencies at the bottom).";
  });
  slider.addEventListener("input", () => setStep(Number(slider.value)));
  // ... and what it heard: 1 s of binaural audio (stereo, left ear first), one step or the
  // whole episode step by step.
  const audio = h("audio", { id: "step-audio", controls: true, preload: "none" }) as HTMLAudioElement;
  const playButton = h("button", { id: "play-episode", class: "btn btn-small", type: "button" }, "▶ Play episode");
  const audioRow = h("div", { class: "audio-row" }, audio, playButton);
  let playing: ReturnType<typeof setInterval> | null = null;
  audio.addEventListener("error", () => {
    if (!audio.getAttribute("src")) return;
    stopPlaying();
    audioRow.hidden = true;
  });
  audio.addEventListener("loadedmetadata", () => (audioRow.hidden = false));
  const audioUrl = (ep: Episode, step: number) => `/api/runs/${ep.run_id}/episodes/${ep.id}/audio.wav?t=${step}`;
  function stopPlaying(): void {
    if (playing) clearInterval(playing);
    playing = null;
    playButton.textContent = "▶ Play episode";
  }
  playButton.addEventListener("click", () => {
    if (playing) return stopPlaying();
    const last = Number(slider.max);
    let next = Number(slider.value) >= last ? 0 : Number(slider.value);
    const tick = () => {
      if (disposed || next > last || !opened) return stopPlaying();
      slider.value = String(next);
      setStep(next);
      audio.src = audioUrl(opened, next);
      void audio.play().catch(() => undefined); // a browser that refuses still shows the steps
      next += 1;
    };
    playButton.textContent = "■ Stop";
    tick();
    playing = setInterval(tick, 1000); // a step per second: each clip is 1 s
  });

  // The episode as a video (the view, the map and the sound, step by step), rendered by the
  // server: fetched with a spinner and the bytes received, then saved and shown.
  const videoView = h("select", { id: "video-view", "aria-label": "what the agent sees" }, h("option", { value: "depth" }, "depth"), h("option", { value: "rgb" }, "RGB"));
  const videoFps = h("input", { id: "video-fps", type: "number", min: 1, max: 30, step: 1, value: 4, "aria-label": "steps per second" }) as HTMLInputElement;
  // Side by side, an MP4 plays one walk's binaural sound (two mixed would place neither source).
  const videoAudio = h("select", { id: "video-audio", "aria-label": "whose sound the video plays" }, h("option", { value: "run" }, "this run's"), h("option", { value: "baseline" }, "the baseline's"));
  const videoAudioLabel = h("label", { hidden: true }, "sound ", videoAudio);
  const videoButton = h("button", { id: "export-video", class: "btn btn-small", type: "button" }, "Export video (MP4)");
  const videoStatus = h("div", { id: "video-status", class: "video-status", "aria-live": "polite" });
  const slideLinks = h("span", { class: "video-slides" });
  const videoRow = h(
    "div",
    { class: "video-row", id: "video-export" },
    h("span", { class: "exports-label" }, "Video:"),
    h("label", {}, "view ", videoView),
    h("label", {}, "steps/s ", videoFps),
    videoAudioLabel,
    videoButton,
    slideLinks,
  );
  let videoSeq = 0;
  let videoObjectUrl: string | null = null;
  const videoQuery = (fmt: "mp4" | "gif" | "webp") => ({
    baseline,
    fps: videoFps.value,
    view: videoView.value,
    audio: fmt === "mp4" && baseline !== null && videoAudio.value === "baseline" ? "baseline" : null,
  });
  function videoName(ep: Episode, fmt: string): string {
    const side = baseline === null ? "" : `-vs-run${baseline}`;
    return `run${ep.run_id}${side}-episode${ep.episode_id.replace(/[^\w-]/g, "_")}.${fmt}`;
  }
  function resetVideo(): void {
    videoSeq += 1;
    clear(videoStatus);
    videoButton.disabled = false;
    if (videoObjectUrl) URL.revokeObjectURL(videoObjectUrl);
    videoObjectUrl = null;
    if (!opened) return;
    const ep = opened;
    videoButton.textContent = baseline === null ? "Export video (MP4)" : `Export video beside run #${baseline} (MP4)`;
    videoAudioLabel.hidden = baseline === null;
    clear(slideLinks);
    slideLinks.append(
      h("span", { class: "muted" }, "silent, for slides: "),
      ...(["gif", "webp"] as const).map((fmt) => {
        const a = exportLink("episode-video", fmt, videoUrl(ep.run_id, ep.id, fmt, videoQuery(fmt)), fmt === "webp" ? "WebP" : "GIF");
        a.download = videoName(ep, fmt);
        return a;
      }),
    );
  }
  videoView.addEventListener("change", resetVideo);
  videoFps.addEventListener("change", resetVideo);
  videoAudio.addEventListener("change", resetVideo);
  videoButton.addEventListener("click", () => void exportVideo());
  async function exportVideo(): Promise<void> {
    if (!opened) return;
    const ep = opened;
    const fps = Number(videoFps.value);
    if (!Number.isInteger(fps) || fps < 1 || fps > 30) {
      clear(videoStatus);
      videoStatus.append(h("div", { class: "state state-error", role: "alert" }, "Steps per second: a whole number from 1 to 30."));
      return;
    }
    resetVideo();
    const seq = videoSeq;
    videoButton.disabled = true;
    const started = Date.now();
    const bar = h("progress", { id: "video-progress", max: 1 }) as HTMLProgressElement;
    bar.removeAttribute("value"); // indeterminate while the server renders
    const text = h("span", {}, `Rendering ${ep.trajectory.length} steps…`);
    videoStatus.append(h("div", { class: "state state-loading", role: "status" }, h("span", { class: "spinner" }), text, bar));
    const timer = setInterval(() => {
      if (bar.hasAttribute("value")) return;
      text.textContent = `Rendering ${ep.trajectory.length} steps… ${Math.round((Date.now() - started) / 1000)} s`;
    }, 1000);
    try {
      const blob = await fetchBlob(videoUrl(ep.run_id, ep.id, "mp4", videoQuery("mp4")), (received, total) => {
        if (seq !== videoSeq) return;
        if (total) bar.value = received / total;
        text.textContent = `Downloading ${(received / 1e6).toFixed(1)} MB`;
      });
      if (disposed || seq !== videoSeq) return;
      clear(videoStatus);
      videoObjectUrl = URL.createObjectURL(blob);
      const name = videoName(ep, "mp4");
      const save = h("a", { id: "video-download", class: "btn btn-small", href: videoObjectUrl, download: name }, `Save ${name} again`);
      videoStatus.append(
        h("div", { class: "muted" }, `${name}: ${(blob.size / 1e6).toFixed(2)} MB, made in ${((Date.now() - started) / 1000).toFixed(1)} s. `, save),
        h("video", { id: "video-preview", class: "video-preview", src: videoObjectUrl, controls: true, preload: "metadata" }),
      );
      save.click(); // the download itself
    } catch (err) {
      if (disposed || seq !== videoSeq) return;
      clear(videoStatus);
      videoStatus.append(errorBox(err, () => void exportVideo()));
    } finally {
      clearInterval(timer);
      if (seq === videoSeq) videoButton.disabled = false;
    }
  }

  // Runs to compare with: finished ones of the same task (dataset and sounds: the same
  // episodes), the same seed first, then the concat baselines, newest first.
  void api
    .listRuns({ status: "finished", limit: 200, sort: "-id" })
    .then((page) => {
      if (disposed) return;
      const fit = page.items.filter((r) => r.id !== run.id && r.dataset === run.dataset && r.sounds === run.sounds);
      const rank = (r: RunSummary) => [Number(r.seed !== run.seed), Number(r.fusion !== "concat"), -r.id];
      fit.sort((a, b) => {
        const [x, y] = [rank(a), rank(b)];
        return x[0] - y[0] || x[1] - y[1] || x[2] - y[2];
      });
      for (const r of fit) {
        baselineSel.append(h("option", { value: r.id, title: r.name || "" }, `#${r.id} ${r.fusion}, seed ${r.seed}${r.seed === run.seed ? " (same seed)" : ""}`));
      }
      if (!fit.length) baselineSel.append(h("option", { value: "", disabled: true }, `no finished run on ${run.dataset}, ${run.sounds}`));
    })
    .catch(() => baselineSel.append(h("option", { value: "", disabled: true }, "could not list runs")));

  function setStep(t: number): void {
    const main = views[0];
    if (!main) return;
    const pose = main.setStep(t);
    for (const v of views.slice(1)) v.setStep(t);
    if (opened && pose && recreatable) {
      const ep = opened;
      if (frameTimer) clearTimeout(frameTimer);
      frameTimer = setTimeout(() => (frame.src = `/api/runs/${ep.run_id}/episodes/${ep.id}/frame.png?t=${pose.step}`), 120);
      if (!playing) audio.src = audioUrl(ep, pose.step);
    }
    if (pose) {
      const heading = pose.heading === null ? "" : `, heading ${pose.heading.toFixed(0)}°`;
      stepLabel.textContent = `step ${pose.step} / ${main.steps - 1} — x ${pose.x.toFixed(2)} m, y ${pose.y.toFixed(2)} m${heading}`;
    } else {
      stepLabel.textContent = "no trajectory recorded";
    }
  }

  function open(ep: Episode): void {
    stopPlaying();
    opened = ep;
    const view = trajectoryView(ep, "trajectory", 380);
    views = [view];
    view.setHeat(showHeat);
    drawPlan(view, ep);
    const heatToggle = h("input", {
      type: "checkbox",
      id: "heat-toggle",
      checked: showHeat,
      onchange: () => {
        showHeat = heatToggle.checked;
        for (const v of views) v.setHeat(showHeat);
      },
    }) as HTMLInputElement;
    slider.max = String(Math.max(0, view.steps - 1));
    slider.value = "0";
    slider.disabled = view.steps < 2;
    // A map only where the run logged the path (a run trained elsewhere may send metrics alone).
    const walked = ep.trajectory.length > 0;
    frame.hidden = !recreatable;
    frameNote.textContent = recreatable ? frameNote.textContent : "";
    audioRow.hidden = !recreatable;
    if (!recreatable) frame.removeAttribute("src");
    clear(detail);
    append(detail, [
      h(
        "div",
        { class: "episode-head" },
        h("h3", {}, `Episode ${ep.episode_id}`),
        // A run trained elsewhere may not say its scene or sound: left out, not " ·  · ".
        h("span", { class: "muted" }, [ep.scene_id, ep.sound, `${ep.split}/${ep.sounds}`, `checkpoint ${ep.checkpoint_update ?? "—"}`].filter(Boolean).join(" · ")),
      ),
      h(
        "div",
        { class: "episode-stats" },
        stat("success", ep.success >= 0.5 ? "yes" : "no"),
        stat("SPL", pct(ep.spl)),
        stat("SNA", pct(ep.sna)),
        stat("steps", int(ep.num_steps)),
        stat("collisions", ep.collisions == null ? "—" : String(ep.collisions)),
        stat("geodesic", metres(ep.geodesic_distance, 1)),
        stat("left to goal", metres(ep.distance_to_goal, 2)),
      ),
      walked ? null : h("div", { class: "state state-empty", id: "no-trajectory" }, "This episode has no trajectory: its run logged only its metrics."),
      h(
        "div",
        { class: "trajectory-box", hidden: !walked },
        view.el,
        h(
          "div",
          { class: "legend-list" },
          h("div", {}, h("span", { class: "swatch swatch-path" }), "agent path (dark → light over time)"),
          h("div", {}, h("span", { class: "swatch", style: "background:rgb(0,200,0)" }), "shortest path"),
          h("div", {}, h("span", { class: "dot", style: "background:rgb(0,0,200)" }), "start"),
          h("div", {}, h("span", { class: "dot", style: "background:rgb(200,0,0)" }), "goal"),
          h("div", {}, h("span", { class: "dot", style: "background:#ffb000" }), "agent at the chosen step"),
          h("label", { class: "heat-toggle", title: "where the agent spent its steps (turns and bumps count)" }, heatToggle, " visits (heat map)"),
        ),
      ),
      h("div", { class: "slider-row", hidden: !walked }, h("label", { for: "time-slider" }, "Time"), slider),
      walked ? stepLabel : null,
      frame,
      frameNote,
      audioRow,
      recreatable ? videoRow : null,
      recreatable ? videoStatus : null,
      h("div", { class: "baseline-row" }, h("label", { for: "baseline" }, "Compare with baseline"), baselineSel),
      compareBox,
    ]);
    setStep(0);
    resetVideo();
    void showCompare(ep);
    onShow(ep, baseline);
  }

  async function showCompare(ep: Episode): Promise<void> {
    const seq = ++compareSeq;
    clear(compareBox);
    views = views.slice(0, 1);
    if (baseline === null) {
      compareBox.append(h("div", { class: "muted" }, "Choose a run to see how it walked the same episode."));
      return;
    }
    if (ep.split !== "val" && ep.split !== "test") {
      compareBox.append(h("div", { class: "muted" }, `Only val and test episodes can be compared (this one is ${ep.split}).`));
      return;
    }
    compareBox.append(loading("Loading the baseline's episode…"));
    try {
      const found = await api.compareEpisode([run.id, baseline], ep.episode_id, ep.split, ep.sounds);
      if (disposed || seq !== compareSeq) return;
      clear(compareBox);
      const other = found[String(baseline)];
      const extent = mapExtent(other ? [ep, other] : [ep]); // one scale for both sides
      const side = (title: string, e: Episode | null | undefined, note: string) => {
        if (!e) return h("div", { class: "compare-side" }, h("h4", {}, title), empty(note));
        const v = trajectoryView(e, undefined, 260, extent);
        v.setHeat(showHeat);
        views.push(v);
        drawPlan(v, e);
        return h(
          "div",
          { class: "compare-side" },
          h("h4", {}, title, h("span", { class: "spl" }, ` SPL ${pct(e.spl)} · ${e.success >= 0.5 ? "success" : "failure"}`)),
          h("div", { class: "muted" }, `checkpoint ${e.checkpoint_update ?? "—"} · ${int(e.num_steps)} steps`),
          v.el,
        );
      };
      // The same two paths as a paper figure (and the steps it draws as CSV).
      const query = { runs: `${run.id},${baseline}`, episodes: ep.episode_id, split: ep.split, sounds: ep.sounds };
      const exports = h(
        "div",
        { class: "exports" },
        h("span", { class: "exports-label" }, "Export figure:"),
        ...["pdf", "svg", "png", "csv"].map((fmt) =>
          exportLink("trajectories", fmt, urls.figure("trajectories", fmt, query)),
        ),
      );
      compareBox.append(
        h(
          "div",
          { class: "compare-grid" },
          side(`This run #${run.id}`, ep, ""),
          side(`Run #${baseline}`, other, `Run #${baseline} has not evaluated episode ${ep.episode_id} on ${ep.split}/${ep.sounds}.`),
        ),
      );
      if (other) compareBox.append(exports);
      setStep(Number(slider.value));
    } catch (err) {
      if (disposed || seq !== compareSeq) return;
      clear(compareBox);
      compareBox.append(errorBox(err, () => void showCompare(ep)));
    }
  }

  return {
    open,
    destroy() {
      disposed = true;
      stopPlaying();
      if (videoObjectUrl) URL.revokeObjectURL(videoObjectUrl);
    },
  };
}

/** The scene's floor plan under a map, once fetched; without it (SoundSpaces data that is not
 * on the server) the map keeps its grid. */
function drawPlan(view: TrajectoryView, ep: Episode): void {
  api.floorPlan(ep.run_id, ep.scene_id).then(
    (plan) => view.setPlan(plan),
    () => view.el.classList.add("no-plan"),
  );
}

/** "3.2 m", or "—" alone for a distance not measured. */
export function metres(v: number | null, digits: number): string {
  const text = num(v, digits);
  return text === "—" ? text : `${text} m`;
}

function stat(label: string, value: string): HTMLElement {
  return h("div", { class: "stat" }, h("div", { class: "stat-label" }, label), h("div", { class: "stat-value" }, value));
}
