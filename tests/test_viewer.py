"""The viser 3D viewer: starts on a free port, draws scene and paths as nodes, stops cleanly."""

import socket
import time
from pathlib import Path

import httpx
import pytest
from conftest import episode_row
from fastapi.testclient import TestClient

from backend.api.app import create_app
from backend.viewer import Viewer
from trainer.presets import preset_config


@pytest.fixture
def viewer(store):
    v = Viewer(store, port=0, poll=0.2)
    yield v
    v.stop()


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_scene_paths_and_live_updates(store, viewer):
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.add_episodes(a, [episode_row("3", 0.8, scene_id="tiny-000")])
    assert port_open(viewer.port)
    page = httpx.get(f"http://127.0.0.1:{viewer.port}/")
    assert page.status_code == 200 and "x-frame-options" not in page.headers  # embeddable
    assert viewer.show([a, b], "3") == {"drawn": [a]}
    nodes = viewer.node_names()
    for name in ("/scene/mesh", "/episode/shortest_path", "/episode/start", "/episode/goal",
                 f"/runs/run{a}"):  # fmt: skip
        assert name in nodes
    assert f"/runs/run{b}" not in nodes
    # The camera frames the episode (its paths span 0.25..0.75 m on y = 0.25; at least 2 m
    # shown): looking at their middle from the south and above, not at whatever wall.
    import numpy as np

    assert np.allclose(viewer.server.initial_camera.look_at, (0.5, 0.25, 0.0))
    assert np.allclose(viewer.server.initial_camera.position, (0.5, 0.25 - 1.4, 3.6))
    # A running job evaluates the episode: the live viewer draws it without being asked.
    store.add_episodes(b, [episode_row("3", 0.4, scene_id="tiny-000")])
    deadline = time.time() + 10
    while f"/runs/run{b}" not in viewer.node_names() and time.time() < deadline:
        time.sleep(0.1)
    assert f"/runs/run{b}" in viewer.node_names()
    assert "SPL 0.40" in viewer._legend.content


def test_the_app_starts_and_stops_its_viewer(settings, monkeypatch):
    import dataclasses

    with TestClient(create_app(dataclasses.replace(settings, viewer_port=0))) as client:
        info = client.get("/api/viewer").json()
        port = info["port"]
        assert port_open(port)
        client.post("/api/runs", json={"preset": "smoke"})
        r = client.post("/api/viewer/show", json={"runs": [1], "episode_id": "9"})
        assert r.status_code == 200 and r.json() == {"drawn": []}
        assert (
            client.post("/api/viewer/show", json={"runs": [7], "episode_id": "9"}).status_code
            == 404
        )
        assert (
            client.post("/api/viewer/show", json={"runs": [], "episode_id": "9"}).status_code == 422
        )
        # An id beyond what the database stores is a 422, not a 500 from the driver.
        huge = client.post("/api/viewer/show", json={"runs": [2**70], "episode_id": "9"})
        assert huge.status_code == 422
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
    import dataclasses

    app = create_app(
        dataclasses.replace(settings, viewer_port=0, token="s3cret"), bind_host="0.0.0.0"
    )
    with TestClient(app) as client:
        port = client.get("/api/viewer").json()["port"]
        assert port_open(port)
        assert listening_addresses(port) == {"127.0.0.1"}
        body = {"runs": [1], "episode_id": "9"}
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
