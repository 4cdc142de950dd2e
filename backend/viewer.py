"""The 3D viewer (viser, on its own port): a scene's mesh and several runs' walks of one episode.

The dashboard embeds it in an ``<iframe>`` and picks what it shows through the API
(``POST /api/viewer/show``); its own GUI (runs, episode, live) does the same. With "live" on,
a background thread looks for newer evaluations of the chosen episode every few seconds, so a
running job's new checkpoint shows up without a reload.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from .queries import same_episode
from .store import Store

# Distinct colours for the runs (tab10 without green and red: those mark the path and the goal).
RUN_COLOURS = [(31, 119, 180), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194),
               (127, 127, 127), (188, 189, 34), (23, 190, 207)]  # fmt: skip
PATH_HEIGHT = 0.05  # m above the floor, so lines are not hidden in it
SHORTEST = (0, 200, 0)
START, GOAL = (0, 0, 200), (200, 0, 0)


@dataclass
class Selection:
    runs: list[int] = field(default_factory=list)
    episode_id: str | None = None
    split: str = "val"
    sounds: str = "heard"


def segments(points: np.ndarray) -> np.ndarray:
    """(N, 2 or 3) polyline -> (N - 1, 2, 3) line segments at PATH_HEIGHT."""
    p = np.asarray(points, dtype=np.float32)[:, :2]
    p3 = np.concatenate([p, np.full((len(p), 1), PATH_HEIGHT, np.float32)], axis=1)
    return np.stack([p3[:-1], p3[1:]], axis=1)


def camera_framing(episodes) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(camera position, look-at point) that shows every path of ``episodes``: looking at the
    middle of their bounding box, from 0.7 spans south of it and 1.8 spans up (z is up): steep
    enough that the walls hide little of the paths."""
    points = np.array(
        [p[:2] for e in episodes for p in (*e.trajectory, *e.shortest_path) if len(p) >= 2]
    ).reshape(-1, 2)
    lo, hi = points.min(axis=0), points.max(axis=0)
    (cx, cy), span = (lo + hi) / 2, max(float((hi - lo).max()), 2.0)
    return (float(cx), float(cy) - 0.7 * span, 1.8 * span), (float(cx), float(cy), 0.0)


class Viewer:
    def __init__(self, store: Store, host: str = "127.0.0.1", port: int = 0, poll: float = 3.0):
        import viser

        self.store = store
        self.server = viser.ViserServer(host=host, port=port, label="AVNav Lab", verbose=False)
        self.selection = Selection()
        self.shown: dict[int, int] = {}  # run -> id of the episode row drawn
        self.scene_id: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._gui()
        self._poller = threading.Thread(target=self._poll, args=(poll,), daemon=True)
        self._poller.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**AVNav Lab** — the same episode walked by several runs")
        self._runs = gui.add_text("Runs", "", hint="comma-separated run ids")
        self._episode = gui.add_text("Episode", "", hint="episode id")
        self._live = gui.add_checkbox("Live", True, hint="follow new evaluations")
        show = gui.add_button("Show")
        self._legend = gui.add_markdown("")

        @show.on_click
        def _(_event) -> None:
            runs = [int(r) for r in self._runs.value.split(",") if r.strip().isdigit()]
            self.show(runs, self._episode.value.strip() or None)

    def show(self, runs: list[int], episode_id: str | None, split: str = "val",
             sounds: str = "heard") -> dict:  # fmt: skip
        """Draw ``episode_id`` as each of ``runs`` last walked it; returns what was drawn."""
        with self._lock:
            self.selection = Selection(list(runs), episode_id, split, sounds)
            self._runs.value = ",".join(map(str, runs))
            self._episode.value = episode_id or ""
            return self._redraw(force=True)

    def _redraw(self, force: bool = False) -> dict:
        sel = self.selection
        if not sel.runs or sel.episode_id is None:
            return {"drawn": []}
        found = same_episode(self.store, sel.runs, sel.episode_id, sel.split, sel.sounds)
        latest = {r: e.id for r, e in found.items() if e is not None}
        if not force and latest == self.shown:
            return {"drawn": sorted(latest)}
        scene = self.server.scene
        scene.reset()
        self.shown = latest
        episodes = [e for e in found.values() if e is not None]
        if not episodes:
            self._legend.content = f"episode {sel.episode_id}: not evaluated by these runs yet"
            return {"drawn": []}
        self._draw_scene(episodes[0], found)
        lines = []
        for i, (run_id, e) in enumerate(found.items()):
            colour = RUN_COLOURS[i % len(RUN_COLOURS)]
            if e is None:
                lines.append(f"- run {run_id}: not evaluated")
                continue
            if len(e.trajectory) > 1:
                scene.add_line_segments(
                    f"/runs/run{run_id}", segments(e.trajectory), colour, thickness=0.04
                )
            hexcol = "#{:02x}{:02x}{:02x}".format(*colour)
            lines.append(f"- <span style='color:{hexcol}'>■</span> run {run_id}: SPL {e.spl:.2f}")
        self._legend.content = "\n".join(lines) + "\n- green: shortest path"
        return {"drawn": sorted(latest)}

    def _draw_scene(self, episode, found) -> None:
        from trainer.sim import resolve_dataset

        run = self.store.get_run(next(r for r, e in found.items() if e is not None))
        scene_data = resolve_dataset(run.dataset).scene(episode.scene_id)
        scene = self.server.scene
        if scene_data.mesh is not None:
            scene.add_mesh_trimesh("/scene/mesh", scene_data.mesh)
        self.scene_id = episode.scene_id
        if len(episode.shortest_path) > 1:
            scene.add_line_segments(
                "/episode/shortest_path", segments(episode.shortest_path), SHORTEST, thickness=0.06
            )
        start, goal = episode.trajectory[0], episode.shortest_path[-1]
        scene.add_icosphere("/episode/start", 0.12, START, position=(*start[:2], 0.12))
        scene.add_icosphere("/episode/goal", 0.12, GOAL, position=(*goal[:2], 0.12))
        self._frame([e for e in found.values() if e is not None])

    def _frame(self, episodes) -> None:
        """Point every camera at the episode from above and to the south, far enough back
        that all runs' paths and the shortest path are in view (not at a wall of the house)."""
        position, look_at = camera_framing(episodes)
        self.server.initial_camera.position = position  # new tabs and "Reset View"
        self.server.initial_camera.look_at = look_at
        for client in self.server.get_clients().values():
            client.camera.position = position
            client.camera.look_at = look_at

    def node_names(self) -> list[str]:
        return sorted(self.server.scene._handle_from_node_name)  # viser keeps no public list

    def _poll(self, every: float) -> None:
        while not self._stop.wait(every):
            if self._live.value:
                try:
                    with self._lock:
                        self._redraw()
                except Exception as exc:  # keep the viewer alive; the GUI says what went wrong
                    self._legend.content = f"could not refresh: {exc}"

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
