"""The viser 3D viewer: starts on a free port, draws scene and paths per tab (view), refuses a
foreign Origin or Host at the handshake, escapes what it draws from data, and stops cleanly."""

import contextlib
import dataclasses
import socket
import threading
import time
from functools import partial
from pathlib import Path

import httpx
import numpy as np
import pytest
from conftest import episode_row
from fastapi.testclient import TestClient

from backend.api.app import create_app
from backend.viewer import NOTHING_YET, Viewer, plain, refusal, view_key
from trainer.presets import preset_config

KEY_A = "a" * 32  # a well-formed key (view_key), never issued


@pytest.fixture
def viewer(store):
    v = Viewer(store, port=0, poll=0.2)
    yield v
    v.stop()


class Tab:
    """A viser client as a browser tab is one: the websocket with viser's subprotocol, one camera
    message (viser counts a client as connected after it), and a thread reading what comes."""

    def __init__(self, port: int, key: str | None = None, origin: str | None = None):
        import msgspec
        import viser
        from viser._messages import ViewerCameraMessage
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        path = f"/view/{key}" if key else "/"
        self.ws = connect(f"ws://127.0.0.1:{port}{path}", origin=origin,
                          subprotocols=[f"viser-v{viser.__version__}"])  # fmt: skip
        camera = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 5.0), fov=1.0, near=0.01,
            far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0),
        )  # fmt: skip
        self.received = 0
        self.closed_with: int | None = None
        with contextlib.suppress(ConnectionClosed):  # a refused tab is closed at once
            self.ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            while True:
                self.ws.recv()
                self.received += 1
        except ConnectionClosed as exc:
            self.closed_with = exc.rcvd.code if exc.rcvd else None

    def close(self) -> None:
        self.ws.close()


def wait_for(condition, timeout: float = 10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if value := condition():
            return value
        time.sleep(0.05)
    return condition()


def view_of(viewer, key, not_client: int | None = None):
    """The one connected tab of view ``key`` (waits for it to connect; ``not_client``: and for
    that client, which has left, to be gone)."""

    def one():
        found = [v for v in viewer.views().values() if v.key == key]
        return found if len(found) == 1 and found[0].client.client_id != not_client else None

    found = wait_for(one)
    assert found, [v.key for v in viewer.views().values()]
    return found[0]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_each_view_draws_its_own_episode_and_follows_new_evaluations(store, viewer):
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_episodes(a, [episode_row("3", 0.8, scene_id="tiny-000"),
                           episode_row("5", 0.6, scene_id="tiny-001")])  # fmt: skip
    assert port_open(viewer.port)
    page = httpx.get(f"http://127.0.0.1:{viewer.port}/")
    assert page.status_code == 200 and "x-frame-options" not in page.headers  # embeddable
    key_a, key_b = viewer.issue_view(), viewer.issue_view()
    assert key_a != key_b and view_key(f"/view/{key_a}") == key_a
    tab_a, tab_b = Tab(viewer.port, key_a), Tab(viewer.port, key_b)
    view_a, view_b = view_of(viewer, key_a), view_of(viewer, key_b)
    assert view_a.legend.content == NOTHING_YET
    assert viewer.show(key_a, [a, b], "3") == {"drawn": [a]}
    assert viewer.show(key_b, [a], "5") == {"drawn": [a]}
    nodes = viewer.node_names(view_a)
    for name in ("/scene/mesh", "/episode/shortest_path", "/episode/start", "/episode/goal",
                 f"/runs/run{a}"):  # fmt: skip
        assert name in nodes
    assert f"/runs/run{b}" not in nodes
    assert "episode 3" in view_a.legend.content and "SPL 0.80" in view_a.legend.content
    assert "episode 5" in view_b.legend.content and "SPL 0.60" in view_b.legend.content
    # Each tab's camera frames its own episode (episode 3's paths span 0.25..0.75 m on
    # y = 0.25; at least 2 m shown): from the south and above, not at whatever wall.
    assert np.allclose(view_a.client.camera.look_at, (0.5, 0.25, 0.0), atol=1e-3)
    assert np.allclose(view_a.client.camera.position, (0.5, 0.25 - 1.4, 3.6), atol=1e-3)
    # A running job evaluates the episode: the live view draws it without being asked, and
    # the other view stays as it was.
    store.add_episodes(b, [episode_row("3", 0.4, scene_id="tiny-000")])
    assert wait_for(lambda: f"/runs/run{b}" in viewer.node_names(view_a))
    # The poll thread adds the node, then the legend: waited for too.
    assert wait_for(lambda: "SPL 0.40" in view_a.legend.content), view_a.legend.content
    assert f"/runs/run{b}" not in viewer.node_names(view_b) and "episode 5" in view_b.legend.content
    # A second tab of view A (a reload, "open in a new tab") gets A's selection; B's is B's.
    tab_a.close()
    tab_a2 = Tab(viewer.port, key_a)
    again = view_of(viewer, key_a, not_client=view_a.client.client_id)
    assert wait_for(lambda: "SPL 0.40" in again.legend.content), again.legend.content
    assert f"/runs/run{b}" in viewer.node_names(again)
    with pytest.raises(KeyError):  # a key the viewer did not issue draws nowhere
        viewer.show(KEY_A, [a], "3")
    for tab in (tab_a2, tab_b):
        tab.close()


def test_a_foreign_origin_host_or_key_is_refused_before_anything_is_sent(store, viewer):
    key = viewer.issue_view()
    # Another site's page; the viewer's own page with a key nobody issued, or none (a page of
    # the viewer's origin runs whatever script the server in its ?websocket= sends it, so a
    # hostile page can run script there, but it cannot have the dashboard's key).
    for origin, path_key in (("http://evil.example", key),
                             (f"http://127.0.0.1:{viewer.port}", KEY_A),
                             (f"http://127.0.0.1:{viewer.port}", None)):  # fmt: skip
        refused = Tab(viewer.port, path_key, origin=origin)
        assert wait_for(lambda t=refused: t.closed_with == 1008), (origin, path_key)
        assert refused.received == 0 and viewer.views() == {}, (origin, path_key)
    # The viewer's own page with an issued key is admitted.
    own = Tab(viewer.port, key, origin=f"http://127.0.0.1:{viewer.port}")
    assert view_of(viewer, key) and wait_for(lambda: own.received > 0)
    assert own.closed_with is None
    own.close()
    # A DNS-rebinding page: same origin as far as the browser knows, but a Host not ours.
    hosts = frozenset({"127.0.0.1", "localhost", "::1"})
    assert refusal({"Host": "evil.example:8080", "Origin": "http://evil.example:8080"}, hosts)
    assert refusal({"Host": "127.0.0.1:8080", "Origin": "http://evil.example"}, hosts)
    assert refusal({"Host": "127.0.0.1:8080", "Origin": "http://127.0.0.1:8080"}, hosts) is None
    assert refusal({"Host": "localhost:8080"}, hosts) is None  # no Origin: not a browser page


def test_issued_keys_are_kept_within_a_bound_but_never_an_open_tab_s(viewer, monkeypatch):
    import backend.viewer

    monkeypatch.setattr(backend.viewer, "KEPT_VIEWS", 3)
    first = viewer.issue_view()
    tab = Tab(viewer.port, first)
    view_of(viewer, first)
    later = [viewer.issue_view() for _ in range(5)]
    assert set(viewer._kept) == {first, *later[-2:]}  # the open tab's, and the newest
    tab.close()


def test_no_tab_can_open_a_public_share_tunnel(viewer, monkeypatch):
    import msgspec
    from viser._messages import ShareUrlRequest

    asked = []
    monkeypatch.setattr(viewer.server, "request_share_url", lambda *a, **k: asked.append(a))
    key = viewer.issue_view()
    tab = Tab(viewer.port, key)
    view_of(viewer, key)
    tab.ws.send(msgspec.msgpack.encode(ShareUrlRequest().as_serializable_dict()))
    time.sleep(1.0)
    assert asked == [] and tab.closed_with is None
    tab.close()


def test_text_from_data_is_drawn_literally(store, viewer):
    (a,) = store.create_runs([preset_config("smoke")])
    evil = "<img src=x onerror=alert(1)>[x](javascript:alert(2))"
    store.add_episodes(a, [episode_row(evil, 0.5, scene_id="tiny-000")])
    key = viewer.issue_view()
    tab = Tab(viewer.port, key)
    view = view_of(viewer, key)
    assert viewer.show(key, [a], evil) == {"drawn": [a]}
    legend = view.legend.content
    assert "<img" not in legend and "&lt;img src=x onerror=alert\\(1\\)&gt;" in legend
    assert "\\[x\\]\\(javascript:alert\\(2\\)\\)" in legend
    viewer.show(key, [a], "<b>never</b>")
    assert "<b>" not in view.legend.content
    assert plain("a_b*c") == "a\\_b\\*c"
    assert plain('it\'s "so"') == 'it\'s "so"'  # quotes are text here, not attributes
    tab.close()


def test_view_keys_come_only_from_the_view_path():
    assert view_key(f"/view/{KEY_A}") == KEY_A
    assert view_key(f"/view/{KEY_A}/?x=1") == KEY_A
    for path in ("/", "/view/", "/view/short", f"/view/{KEY_A}/../x", f"/other/{KEY_A}",
                 f"/view/{KEY_A.upper()}", f"/view/{KEY_A}0"):  # fmt: skip
        assert view_key(path) is None, path


def test_the_viewer_has_no_controls_that_choose_what_it_shows(store, viewer):
    """What a view shows is chosen through the API only (with the token, when one is set): its
    GUI has the Live switch and text, no run or episode fields, no buttons."""
    key = viewer.issue_view()
    tab = Tab(viewer.port, key)
    gui = view_of(viewer, key).client.gui
    inputs = sorted(type(h).__name__ for h in gui._gui_input_handle_from_uuid.values())
    assert inputs == ["GuiCheckboxHandle"], inputs
    tab.close()


def test_the_app_starts_and_stops_its_viewer(settings):
    with TestClient(create_app(dataclasses.replace(settings, viewer_port=0))) as client:
        info = client.get("/api/viewer").json()
        port = info["port"]
        assert port_open(port) and set(info) == {"port", "view"}  # nothing of anyone's view
        assert client.get("/api/viewer").json()["view"] != info["view"]  # one for each panel
        client.post("/api/runs", json={"preset": "smoke"})
        body = {"view": info["view"], "runs": [1], "episode_id": "9"}
        r = client.post("/api/viewer/show", json=body)
        assert r.status_code == 200 and r.json() == {"drawn": []}
        r = client.post("/api/viewer/show", json=body | {"view": KEY_A})  # never issued
        assert r.status_code == 404 and "reload the page" in r.json()["detail"]
        assert client.post("/api/viewer/show", json=body | {"runs": [7]}).status_code == 404
        assert client.post("/api/viewer/show", json=body | {"runs": []}).status_code == 422
        # An id beyond what the database stores is a 422, not a 500 from the driver.
        huge = client.post("/api/viewer/show", json=body | {"runs": [2**70]})
        assert huge.status_code == 422
        for bad_view in ("", "short", "../../etc", KEY_A + "!", "g" * 32, KEY_A[:-1]):
            r = client.post("/api/viewer/show", json=body | {"view": bad_view})
            assert r.status_code == 422, bad_view
        no_view = {k: v for k, v in body.items() if k != "view"}
        assert client.post("/api/viewer/show", json=no_view).status_code == 422
    assert not port_open(port)


def test_no_viewer_when_it_is_off(client):
    assert client.get("/api/viewer").status_code == 404


def test_open_in_rerun_serves_the_recording_on_loopback(client, store, settings):
    import rerun as rr

    (run,) = store.create_runs([preset_config("smoke")])
    path = settings.runs_dir / str(run) / "recording.rrd"
    path.parent.mkdir(parents=True)
    rec = rr.RecordingStream("avnav-test")
    rec.save(str(path))
    rec.log("fusion/beta_v", rr.Scalars(0.2))
    rec.flush()
    rec.disconnect()
    assert (
        client.post(f"/api/runs/{run}/rerun", json={}).status_code == 404
    )  # path not recorded yet
    store.set_paths(run, str(path.parent), str(path))
    r = client.post(f"/api/runs/{run}/rerun", json={})
    assert r.status_code == 200
    url = r.json()["url"]
    assert url.startswith("http://127.0.0.1:") and "rerun%2Bhttp%3A%2F%2F127.0.0.1" in url
    page = httpx.get(url.split("?")[0])
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert (
        client.post(f"/api/runs/{run}/rerun", json={}).json()["url"] == url
    )  # one process per file
    web_port = int(url.split(":")[2].split("/")[0])
    client.app.state.rerun.close_all()
    assert not port_open(web_port)


def test_the_viewer_stays_on_loopback_and_drawing_needs_the_token(settings):
    """The viewer has no login: it listens on loopback even when the API listens on every
    address (unless AVNAV_VIEWER_HOST says otherwise), and /show needs the token."""
    app = create_app(
        dataclasses.replace(settings, viewer_port=0, token="s3cret"), bind_host="0.0.0.0"
    )
    with TestClient(app) as client:
        port = client.get("/api/viewer").json()["port"]
        assert port_open(port)
        assert listening_addresses(port) == {"127.0.0.1"}
        body = {"view": client.get("/api/viewer").json()["view"], "runs": [1], "episode_id": "9"}
        assert client.post("/api/viewer/show", json=body).status_code == 401
        headers = {"Authorization": "Bearer s3cret"}
        client.post("/api/runs", json={"preset": "smoke"}, headers=headers)
        assert client.post("/api/viewer/show", json=body, headers=headers).status_code == 200


def listening_addresses(port: int) -> set[str]:
    """The local IPv4 addresses with a socket listening on ``port`` (Linux /proc/net/tcp)."""
    import ipaddress

    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
            found.add(str(ipaddress.IPv4Address(bytes.fromhex(address)[::-1])))
    return found


@pytest.fixture
def served(tmp_path, monkeypatch):
    """The API, dashboard and viewer served by uvicorn on a temporary database: (base URL, app)."""
    import uvicorn
    from test_dashboard import free_port

    from backend.settings import load_settings

    monkeypatch.setenv("AVNAV_DATABASE_URL", f"sqlite:///{tmp_path / 'experiments.db'}")
    monkeypatch.setenv("AVNAV_RUNS", str(tmp_path / "runs"))
    monkeypatch.setenv("AVNAV_VIEWER_PORT", "0")
    monkeypatch.delenv("AVNAV_TOKEN", raising=False)
    app = create_app(load_settings())
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    assert wait_for(lambda: server.started)
    yield f"http://127.0.0.1:{port}", app
    server.should_exit = True
    thread.join(timeout=30)


def test_two_browser_contexts_each_see_their_own_episode(served):
    """Two users open two runs' pages and click an episode each: each embedded viewer draws its
    own, neither changes the other's (screenshots in test-artifacts/screenshots/)."""
    from test_dashboard import CHROMIUM, DIST, SHOTS

    if not DIST.exists() or not Path(CHROMIUM).exists():
        pytest.skip("needs the built dashboard (make test builds it) and Debian's chromium")
    from playwright.sync_api import expect, sync_playwright

    base, app = served
    store = app.state.store
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_episodes(a, [episode_row("3", 0.8, scene_id="tiny-000")])
    store.add_episodes(b, [episode_row("5", 0.6, scene_id="tiny-001")])
    for run in (a, b):
        store.finish(run, "finished")
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        pages = {}
        for run, episode in ((a, "3"), (b, "5")):
            context = browser.new_context(viewport={"width": 1280, "height": 1000})
            context.set_default_timeout(90_000)  # a loaded 2-core machine is slow, not broken
            page = context.new_page()
            page.goto(f"{base}/#/run/{run}")
            page.locator("iframe#viser").scroll_into_view_if_needed()
            # The iframe has connected before its episode is clicked.
            wait_for(partial(lambda n: len(app.state.viewer.views()) >= n, len(pages) + 1), 90)
            page.locator(f'[data-episode-id="{episode}"]').first.click()
            pages[episode] = page
        for episode, other in (("3", "5"), ("5", "3")):
            frame = pages[episode].frame_locator("iframe#viser")
            expect(frame.get_by_text(f"episode {episode} (val/heard)")).to_be_visible()
            expect(frame.get_by_text(f"episode {other} (val/heard)")).to_have_count(0)
            pages[episode].locator("iframe#viser").screenshot(
                path=str(SHOTS / f"viewer-own-view-episode-{episode}.png")
            )
        views = app.state.viewer.views().values()
        assert sorted(v.selection.episode_id for v in views) == ["3", "5"]
        assert len({v.key for v in views}) == 2  # one view key per tab
        browser.close()
