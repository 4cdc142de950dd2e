"""Scene families: counts, determinism, variety, caching and the mesh."""

import json

import numpy as np
import pytest

from trainer.sim import cache
from trainer.sim.families import FAMILIES, get_family, spectrogram_shape
from trainer.sim.floorplan import AGENT_RADIUS, generate_floor_plan
from trainer.sim.materials import MATERIALS
from trainer.sim.mesh import build_mesh
from trainer.sim.navgraph import obstacle_clearance
from trainer.sim.scene import graph_from_plan, load_scene


def test_family_counts_and_splits():
    assert FAMILIES["replica-like"].counts == (9, 4, 5)
    assert FAMILIES["mp3d-like"].counts == (59, 10, 16)
    for fam in FAMILIES.values():
        indices = [i for s in ("train", "val", "test") for i in fam.scene_indices(s)]
        assert indices == list(range(fam.num_scenes))
    assert spectrogram_shape(44100) == (65, 69, 2)
    assert spectrogram_shape(16000) == (65, 26, 2)
    assert FAMILIES["replica-like"].fs == 44100 and FAMILIES["mp3d-like"].fs == 16000


def test_unknown_family_names_the_argument():
    with pytest.raises(ValueError, match="dataset='nope'"):
        get_family("nope")


@pytest.mark.parametrize("family", ["replica-like", "mp3d-like", "tiny"])
def test_same_index_same_scene(family):
    fam = FAMILIES[family]
    a, b = generate_floor_plan(fam, 1), generate_floor_plan(fam, 1)
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
    ma = build_mesh(a, np.random.default_rng(3))
    mb = build_mesh(b, np.random.default_rng(3))
    assert np.array_equal(ma.vertices, mb.vertices) and np.array_equal(ma.faces, mb.faces)
    ga, gb = graph_from_plan(a), graph_from_plan(b)
    assert np.array_equal(ga.neighbors, gb.neighbors)


@pytest.mark.parametrize("family", ["replica-like", "tiny"])
def test_different_indices_different_scenes(family):
    fam = FAMILIES[family]
    plans = {json.dumps(generate_floor_plan(fam, i).to_dict()) for i in range(fam.num_scenes)}
    assert len(plans) == fam.num_scenes


def test_families_have_their_character():
    replica = [generate_floor_plan(FAMILIES["replica-like"], i) for i in range(18)]
    mp3d = [generate_floor_plan(FAMILIES["mp3d-like"], i) for i in range(12)]
    tiny = [generate_floor_plan(FAMILIES["tiny"], i) for i in range(8)]
    assert all(1 <= len(p.rooms) <= 6 for p in replica)
    assert all(1 <= len(p.rooms) <= 2 for p in tiny)
    assert np.mean([len(p.rooms) for p in mp3d]) > 2 * np.mean([len(p.rooms) for p in replica])
    assert np.mean([p.width * p.depth for p in mp3d]) > 4 * np.mean(
        [p.width * p.depth for p in replica]
    )
    assert any(r.kind == "corridor" for p in mp3d for r in p.rooms)
    assert all(p.noisy for p in mp3d) and not any(p.noisy for p in replica)
    # Several rooms need doors; every room of a plan is reachable (one connected graph).
    for p in replica + mp3d:
        assert len(p.doors) >= len(p.rooms) - 1


@pytest.mark.parametrize("family", ["replica-like", "mp3d-like"])
def test_graph_nodes_keep_clearance_and_one_component(family):
    fam = FAMILIES[family]
    plan = generate_floor_plan(fam, 2)
    graph = graph_from_plan(plan)
    assert graph.num_nodes > 50
    clearance = obstacle_clearance(graph.positions, plan.obstacle_rects())
    assert clearance.min() >= AGENT_RADIUS
    assert (graph.hops >= 0).all()  # everything reachable from everything


def test_scene_is_cached_on_disk_and_reloaded_identically():
    fam = FAMILIES["tiny"]
    scene = load_scene(fam, 5)
    folder = cache.scene_dir(fam.scene_id(5))
    assert (folder / "plan.json").exists() and (folder / "graph.npz").exists()
    assert str(folder).startswith(str(cache.cache_root())) and "sim-v" in str(folder)
    again = load_scene(fam, 5)
    assert np.array_equal(scene.graph.positions, again.graph.positions)
    assert np.array_equal(scene.graph.neighbors, again.graph.neighbors)
    mesh = scene.mesh
    assert (folder / "mesh.npz").exists()
    cached_mesh = load_scene(fam, 5).mesh
    assert np.array_equal(mesh.faces, cached_mesh.faces)


def test_mesh_has_a_material_and_room_per_face():
    scene = load_scene(FAMILIES["mp3d-like"], 0)
    mesh = scene.mesh
    material = mesh.face_attributes["material"]
    room = mesh.face_attributes["room"]
    assert len(material) == len(mesh.faces) == len(room)
    assert material.min() >= 0 and material.max() < len(MATERIALS)
    assert set(np.unique(room)) == set(range(len(scene.plan.rooms)))
    # Noisy walls: vertices are jittered off the wall planes.
    clean = build_mesh(scene.plan, None)
    assert len(mesh.faces) > len(clean.faces)
    lo, hi = mesh.bounds
    assert hi[2] == pytest.approx(scene.plan.height)
    assert lo[0] > -0.2 and hi[0] < scene.plan.width + 0.2
