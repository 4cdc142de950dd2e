"""Fixed val/test episode sets and their SoundSpaces json.gz files."""

import gzip
import json

import numpy as np
import pytest

from trainer.sim import cache
from trainer.sim.datasets import ProceduralDataset
from trainer.sim.episodes import min_geodesic
from trainer.sim.families import get_family


@pytest.fixture(scope="module")
def replica():
    return ProceduralDataset(get_family("replica-like"))


def test_fixed_sets_have_soundspaces_sizes_and_filters(replica):
    val = replica.episodes("val", "heard")
    test = replica.episodes("test", "unheard")
    assert len(val) == 500 and len(test) == 1000
    assert {e.scene_id for e in val} == set(replica.scene_ids("val"))
    assert {e.sound for e in val} == {"telephone"}
    assert {e.sound for e in test} <= set(replica.sound_names("test", "unheard"))
    assert len({e.sound for e in test}) == 18
    ratios = []
    for e in val:
        graph = replica.scene(e.scene_id).graph
        assert e.geodesic_distance == pytest.approx(graph.geodesic(e.start, e.goal))
        assert e.geodesic_distance >= min_geodesic(replica.scene(e.scene_id)) - 1e-9
        assert e.num_action == graph.num_action(e.start, e.heading, e.goal)
        assert graph.is_action_consistent(e.start, e.heading, e.goal)
        ratios.append(
            e.geodesic_distance / np.linalg.norm(graph.positions[e.start] - graph.positions[e.goal])
        )
    assert np.mean(np.array(ratios) > 1.1) > 0.85
    assert replica.episodes("train", "heard") is None  # train episodes are sampled on the fly


def test_fixed_sets_are_saved_as_soundspaces_json(replica):
    replica.episodes("val", "heard")
    files = list((cache.cache_root() / "episodes" / "replica-like").glob("val_heard_*.json.gz"))
    assert len(files) == 1
    with gzip.open(files[0], "rt") as f:
        data = json.load(f)
    ep = data["episodes"][0]
    assert set(ep) >= {
        "episode_id",
        "scene_id",
        "start_position",
        "start_rotation",
        "goals",
        "info",
    }
    assert set(ep["info"]) == {"sound", "geodesic_distance", "num_action"}
    assert ep["info"]["sound"] == "telephone.wav" and len(ep["start_rotation"]) == 4
    assert len(ep["goals"][0]["position"]) == 3
    # Read back (a fresh dataset object reads the file instead of generating).
    again = ProceduralDataset(get_family("replica-like")).episodes("val", "heard")
    assert again == replica.episodes("val", "heard")
