"""The 3D viewer (viser, on its own port): a scene's mesh and several runs' walks of one episode.

Every browser tab is a view of its own: what one tab shows (its selection, its scene, its
camera) changes no other tab's. The dashboard embeds the viewer in an ``<iframe>`` whose
websocket URL carries a random view key (``ws://<host>:<port>/view/<key>``) and picks what
that view shows through the API (``POST /api/viewer/show`` with the key); every tab connected
with the key (the iframe, its "open in a new tab", a reload) shows the same, and nobody without
the key can change it. Without a token the viewer also has controls of its own (runs, episode),
which change only the tab they are clicked in; with ``AVNAV_TOKEN`` set it has none: what it
shows is chosen through the API, which needs the token.

The viewer has no login, so it guards its websocket as the API guards its changes
(api/guard.py): a connection whose ``Origin`` is another site's, or whose ``Host`` the server
does not answer (DNS rebinding), is closed before anything is sent to it. Every text drawn from
data (episode ids, errors) is escaped: viser renders a markdown's raw HTML as it is. viser's
share button (a public tunnel to the viewer) is gone, and its request ignored.

With "live" on, a background thread looks for newer evaluations of each view's episode every few
seconds, so a running job's new checkpoint shows up without a reload.
"""

from __future__ import annotations

import html
import logging
import re
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from .api.guard import foreign_origin, host_answered
from .queries import same_episode
from .store import Store

# Distinct colours for the runs (tab10 without green and red: those mark the path and the goal).
RUN_COLOURS = [(31, 119, 180), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194),
               (127, 127, 127), (188, 189, 34), (23, 190, 207)]  # fmt: skip
PATH_HEIGHT = 0.05  # m above the floor, so lines are not hidden in it
SHORTEST = (0, 200, 0)
START, GOAL = (0, 0, 200), (200, 0, 0)
# What the dashboard makes: 32 random hex digits (128 bits: a view nobody was given cannot be
# guessed, so only the tab that made it, through the API, chooses what it shows).
VIEW_KEY = r"[0-9a-f]{32}"
_VIEW_PATH = re.compile(rf"/view/({VIEW_KEY})/?")
KEPT_VIEWS = 1024  # selections remembered for keys no tab has open (a reload gets its own back)
MAX_RUNS = 8
POLICY_VIOLATION = 1008  # websocket close code
INTRO = "**AVNav Lab**: the same episode walked by several runs"

log = logging.getLogger(__name__)


@dataclass
class Selection:
    runs: list[int] = field(default_factory=list)
    episode_id: str | None = None
    split: str = "val"
    sounds: str = "heard"


@dataclass
class ClientView:
    """One connected tab: its selection, what it has drawn and its own GUI."""

    client: object  # viser.ClientHandle
    key: str | None
    selection: Selection = field(default_factory=Selection)
    shown: dict[int, int] = field(default_factory=dict)  # run -> id of the episode row drawn
    legend: object = None
    live: object = None
    runs: object = None  # the run and episode fields, without a token only
    episode: object = None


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


_MARKDOWN = re.compile(r"([\\`*_{}\[\]()#+\-.!|~>])")


def plain(text: object) -> str:
    """``text`` as markdown that shows it literally: HTML escaped (viser renders raw HTML) and
    markdown's punctuation backslashed (no links, emphasis or lists made from data)."""
    return _MARKDOWN.sub(r"\\\1", html.escape(str(text), quote=True))


def view_key(path: str) -> str | None:
    """The view key of a websocket's request path (``/view/<key>``), None for any other."""
    match = _VIEW_PATH.fullmatch(path.split("?", 1)[0])
    return match.group(1) if match else None


def refusal(headers, hosts: frozenset[str] | None) -> str | None:
    """Why a websocket handshake with these headers is refused, None if it is not."""
    host = headers.get("Host", "")
    if not host_answered(host, hosts):
        return f"Host {host!r} is not one this viewer answers"
    if foreign_origin(headers.get("Origin"), host):
        return "cross-origin connection refused"
    return None


class Viewer:
    def __init__(
        self,
        store: Store,
        host: str = "127.0.0.1",
        port: int = 0,
        poll: float = 3.0,
        token_required: bool = False,
        hosts: frozenset[str] | None = None,
    ):
        """``token_required``: the server has a token, so the viewer has no controls of its own;
        ``hosts``: the Host names it answers (api.guard.allowed_hosts), None for any."""
        import viser
        from viser._messages import ShareUrlRequest

        self.store = store
        self.token_required = token_required
        self.hosts = hosts
        self.server = viser.ViserServer(host=host, port=port, label="AVNav Lab", verbose=False)
        self._views: dict[int, ClientView] = {}  # by viser client id
        self._keys: dict[int, str | None] = {}  # client id -> view key, set at the handshake
        self._kept: OrderedDict[str, Selection] = OrderedDict()  # view key -> its selection
        self._lock = threading.RLock()
        self._stop = threading.Event()
        # Before viser's own client handling: the check runs at the handshake, before any
        # message (the scene, the GUI) is sent to the connection.
        self.server._websock_server.on_client_connect(self._admit)
        # viser's share button asks the server to open a public tunnel to it (share.viser.studio):
        # from any tab, the whole viewer on the internet. Neither the button nor the request.
        self.server.gui.configure_theme(show_share_button=False)
        self.server._websock_server.unregister_handler(ShareUrlRequest)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._poller = threading.Thread(target=self._poll, args=(poll,), daemon=True)
        self._poller.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    async def _admit(self, conn) -> None:
        """At the websocket handshake: refuse a foreign Origin or Host, note the view key.
        viser offers no hook here, so this reads its raw connection (the handshake's request);
        if it cannot be found the connection is refused, never admitted unchecked."""
        connection = getattr(self.server._websock_server, "_live_connections", {}).get(
            conn.client_id
        )
        request = getattr(connection, "request", None)
        problem = "cannot check the connection" if request is None else None
        problem = problem or refusal(request.headers, self.hosts)
        if problem is not None:
            log.warning("viewer: %s", problem)
            if connection is not None:
                await connection.close(POLICY_VIOLATION, problem)
            return
        with self._lock:
            self._keys[conn.client_id] = view_key(request.path)

    def _connect(self, client) -> None:
        with self._lock:
            if client.client_id not in self._keys:  # refused at the handshake
                return
            key = self._keys[client.client_id]
            view = ClientView(client, key)
            if key in self._kept:  # a reload, or a tab opened after the dashboard chose
                self._kept.move_to_end(key)
                view.selection = self._kept[key]
            self._gui(view)
            self._views[client.client_id] = view
            self._redraw(view, force=True)

    def _disconnect(self, client) -> None:
        with self._lock:
            self._views.pop(client.client_id, None)
            self._keys.pop(client.client_id, None)

    def _gui(self, view: ClientView) -> None:
        gui = view.client.gui
        gui.add_markdown(INTRO)
        if not self.token_required:  # with a token, what it shows is the API's to choose
            view.runs = gui.add_text("Runs", "", hint="comma-separated run ids")
            view.episode = gui.add_text("Episode", "", hint="episode id")
        view.live = gui.add_checkbox("Live", True, hint="follow new evaluations")
        if not self.token_required:
            show = gui.add_button("Show")

            @show.on_click
            def _(_event) -> None:
                runs = [int(r) for r in view.runs.value.split(",") if r.strip().isdigit()]
                episode = view.episode.value.strip()[:64] or None
                self._choose(view.key, [view], Selection(runs[:MAX_RUNS], episode))

        view.legend = gui.add_markdown("")

    def show(self, key: str, runs: list[int], episode_id: str | None, split: str = "val",
             sounds: str = "heard") -> dict:  # fmt: skip
        """Draw ``episode_id`` as each of ``runs`` last walked it, in every tab of view
        ``key`` (and in any that opens it later); returns the runs that walked it."""
        with self._lock:
            views = [v for v in self._views.values() if v.key == key]
            self._choose(key, views, Selection(list(runs), episode_id, split, sounds))
        found = same_episode(self.store, runs, episode_id, split, sounds) if episode_id else {}
        return {"drawn": sorted(r for r, e in found.items() if e is not None)}

    def _choose(self, key: str | None, views: list[ClientView], selection: Selection) -> None:
        with self._lock:
            if key is not None:
                self._kept[key] = selection
                self._kept.move_to_end(key)
                while len(self._kept) > KEPT_VIEWS:
                    self._kept.popitem(last=False)
            for view in views:
                view.selection = selection
                if view.runs is not None:
                    view.runs.value = ",".join(map(str, selection.runs))
                    view.episode.value = selection.episode_id or ""
                self._redraw(view, force=True)

    def _redraw(self, view: ClientView, force: bool = False) -> None:
        sel, scene = view.selection, view.client.scene
        if not sel.runs or sel.episode_id is None:
            view.legend.content = (
                "Open an episode on the dashboard's run page to draw it here."
                if self.token_required
                else "Give run ids and an episode id, then Show."
            )
            return
        found = same_episode(self.store, sel.runs, sel.episode_id, sel.split, sel.sounds)
        latest = {r: e.id for r, e in found.items() if e is not None}
        if not force and latest == view.shown:
            return
        scene.reset()
        view.shown = latest
        episodes = [e for e in found.values() if e is not None]
        if not episodes:
            view.legend.content = (
                f"episode {plain(sel.episode_id)}: not evaluated by these runs yet"
            )
            return
        self._draw_scene(view, episodes[0], found)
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
        view.legend.content = (
            f"episode {plain(sel.episode_id)} ({sel.split}/{sel.sounds})\n\n"
            + "\n".join(lines)
            + "\n- green: shortest path"
        )

    def _draw_scene(self, view: ClientView, episode, found) -> None:
        from trainer.sim import resolve_dataset

        run = self.store.get_run(next(r for r, e in found.items() if e is not None))
        scene_data = resolve_dataset(run.dataset).scene(episode.scene_id)
        scene = view.client.scene
        if scene_data.mesh is not None:
            scene.add_mesh_trimesh("/scene/mesh", scene_data.mesh)
        if len(episode.shortest_path) > 1:
            scene.add_line_segments(
                "/episode/shortest_path", segments(episode.shortest_path), SHORTEST, thickness=0.06
            )
        start, goal = episode.trajectory[0], episode.shortest_path[-1]
        scene.add_icosphere("/episode/start", 0.12, START, position=(*start[:2], 0.12))
        scene.add_icosphere("/episode/goal", 0.12, GOAL, position=(*goal[:2], 0.12))
        # This tab's camera only: from above and to the south, far enough back that all runs'
        # paths and the shortest path are in view (not at a wall of the house).
        position, look_at = camera_framing([e for e in found.values() if e is not None])
        view.client.camera.position = position
        view.client.camera.look_at = look_at

    def views(self) -> dict[int, ClientView]:
        """The connected tabs by viser client id (for tests and benchmarks)."""
        with self._lock:
            return dict(self._views)

    @staticmethod
    def node_names(view: ClientView) -> list[str]:
        return sorted(view.client.scene._handle_from_node_name)  # viser keeps no public list

    def _poll(self, every: float) -> None:
        while not self._stop.wait(every):
            for view in self.views().values():
                if not view.live.value:
                    continue
                try:
                    with self._lock:
                        self._redraw(view)
                except Exception as exc:  # keep the viewer alive; the GUI says what went wrong
                    view.legend.content = f"could not refresh: {plain(exc)}"

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
