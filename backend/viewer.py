"""The 3D viewer (viser, on its own port): a scene's mesh and several runs' walks of one episode.

Every browser tab is a view of its own: what one tab shows (its selection, its scene, its
camera) changes no other tab's. The dashboard asks the API for a view key (``GET
/api/viewer``: 128 random bits, issued by the viewer), embeds the viewer in an ``<iframe>``
whose websocket URL carries it (``ws://<host>:<port>/view/<key>``) and picks what that view
shows through the API (``POST /api/viewer/show`` with the key, and the token when one is set);
every tab connected with the key (the iframe, its "open in a new tab", a reload) shows the
same. The viewer has no controls of its own that choose what it shows.

The viewer has no login, so its websocket admits only what the dashboard opens: a connection
is closed before anything is sent to it when its ``Host`` is not one the server answers (DNS
rebinding), its ``Origin`` is another site's, or its view key is not one the API issued. The
key is what a hostile page cannot have: viser's page takes its websocket server from its URL
and runs the JavaScript that server sends, so a page elsewhere can run script with the
viewer's own origin; it still cannot read the dashboard's key (another origin: the dashboard's
port), so the viewer admits it to nothing. Every text drawn from data (episode ids, errors) is
escaped: viser renders a markdown's raw HTML as it is. viser's share button (a public tunnel to
the viewer) is gone, and its request ignored.

With "live" on, a background thread looks for newer evaluations of each view's episode every few
seconds, so a running job's new checkpoint shows up without a reload.
"""

from __future__ import annotations

import html
import logging
import re
import secrets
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
# Issued keys remembered, with their selections (a reload gets its own back); past this, the
# oldest with no tab open are forgotten (anyone can ask for keys: a tab open keeps its own).
KEPT_VIEWS = 1024
POLICY_VIOLATION = 1008  # websocket close code
INTRO = "**AVNav Lab**: the same episode walked by several runs"
NOTHING_YET = "Open an episode on the dashboard's run page to draw it here."

log = logging.getLogger(__name__)


@dataclass
class Selection:
    runs: list[int] = field(default_factory=list)
    episode_id: str | None = None
    split: str = "val"
    sounds: str = "heard"


@dataclass
class ClientView:
    """One connected tab: its view key, selection, what it has drawn and its own GUI."""

    client: object  # viser.ClientHandle
    key: str
    selection: Selection = field(default_factory=Selection)
    shown: dict[int, int] = field(default_factory=dict)  # run -> id of the episode row drawn
    legend: object = None
    live: object = None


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
    return _MARKDOWN.sub(r"\\\1", html.escape(str(text), quote=False))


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
        hosts: frozenset[str] | None = None,
    ):
        """``hosts``: the Host names it answers (api.guard.allowed_hosts), None for any."""
        import viser
        from viser._messages import ShareUrlRequest

        self.store = store
        self.hosts = hosts
        self.server = viser.ViserServer(host=host, port=port, label="AVNav Lab", verbose=False)
        self._views: dict[int, ClientView] = {}  # by viser client id
        self._keys: dict[int, str] = {}  # client id -> view key, set as its handshake passed
        self._kept: OrderedDict[str, Selection] = OrderedDict()  # issued key -> its selection
        self._lock = threading.RLock()
        self._stop = threading.Event()
        infra = self.server._websock_server
        # Before viser's own client handling: the check runs at the handshake, before any
        # message (the scene, the GUI) is sent to the connection.
        infra.on_client_connect(self._admit)
        infra.on_client_disconnect(self._gone)  # also the connections never admitted
        # viser's share button asks the server to open a public tunnel to it (share.viser.studio):
        # from any tab, the whole viewer on the internet. Neither the button nor the request.
        self.server.gui.configure_theme(show_share_button=False)
        infra.unregister_handler(ShareUrlRequest)
        self.server.on_client_connect(self._connect)
        self._poller = threading.Thread(target=self._poll, args=(poll,), daemon=True)
        self._poller.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def issue_view(self) -> str:
        """A new view key, which a tab's websocket URL must carry to be admitted."""
        key = secrets.token_hex(16)
        with self._lock:
            self._kept[key] = Selection()
            open_keys = {v.key for v in self._views.values()}
            closed = [k for k in self._kept if k not in open_keys]  # the oldest used first
            for old in closed[: max(len(self._kept) - KEPT_VIEWS, 0)]:
                del self._kept[old]
        return key

    async def _admit(self, conn) -> None:
        """At the websocket handshake: refuse a foreign Host or Origin and a key the API did
        not issue. viser offers no hook here, so this reads its raw connection (the handshake's
        request); one it cannot find gets no key, so no view: it is sent nothing of a run. On
        viser's event loop, so no lock is taken (a redraw holds it through database reads)."""
        connection = getattr(self.server._websock_server, "_live_connections", {}).get(
            conn.client_id
        )
        request = getattr(connection, "request", None)
        if request is None:
            log.warning("viewer: cannot check a connection's handshake: not admitted")
            return
        key = view_key(request.path)
        problem = refusal(request.headers, self.hosts)
        if problem is None and key not in self._kept:
            problem = "not a view the dashboard opened (reload the run page for a new one)"
        if problem is not None:
            log.warning("viewer: %s", problem)
            await connection.close(POLICY_VIOLATION, problem)
            return
        self._keys[conn.client_id] = key  # one dict assignment: atomic under the GIL

    def _gone(self, conn) -> None:
        """On viser's event loop too: no lock, single dict operations (atomic under the GIL)."""
        self._keys.pop(conn.client_id, None)
        self._views.pop(conn.client_id, None)

    def _connect(self, client) -> None:
        key = self._keys.get(client.client_id)
        if key is None:  # refused at the handshake, or gone since
            return
        with self._lock:
            view = ClientView(client, key)
            if key in self._kept:  # a reload, or a tab opened after the dashboard chose
                self._kept.move_to_end(key)
                view.selection = self._kept[key]
            gui = client.gui
            gui.add_markdown(INTRO)
            view.live = gui.add_checkbox("Live", True, hint="follow new evaluations")
            view.legend = gui.add_markdown(NOTHING_YET)
            if client.client_id not in self._keys:  # it left meanwhile
                return
            try:
                self._redraw(view, force=True)
            finally:  # listed once drawn: a view is seen whole (tests, the poller) or not yet
                self._views[client.client_id] = view

    def show(self, key: str, runs: list[int], episode_id: str, split: str = "val",
             sounds: str = "heard") -> dict:  # fmt: skip
        """Draw ``episode_id`` as each of ``runs`` last walked it, in every tab of view
        ``key`` (and in any that opens it later); returns the runs that walked it. KeyError
        for a key the viewer did not issue (or has forgotten)."""
        selection = Selection(list(runs), episode_id, split, sounds)
        with self._lock:
            if key not in self._kept:
                raise KeyError(key)
            self._kept[key] = selection
            self._kept.move_to_end(key)
            for view in list(self._views.values()):
                if view.key == key:
                    view.selection = selection
                    self._redraw(view, force=True)
        found = same_episode(self.store, runs, episode_id, split, sounds)
        return {"drawn": sorted(r for r, e in found.items() if e is not None)}

    def _redraw(self, view: ClientView, force: bool = False) -> None:
        sel, scene = view.selection, view.client.scene
        if not sel.runs or sel.episode_id is None:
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
