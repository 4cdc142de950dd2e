"""Reading SoundSpaces 1.0 data: export a procedural family in that layout and read it back."""

import gzip
import pickle
import shutil

import numpy as np
import pytest

from trainer.sim.agents import oracle_action
from trainer.sim.datasets import ProceduralDataset
from trainer.sim.env import AudioGoalEnv
from trainer.sim.families import get_family
from trainer.sim.soundspaces import SoundSpacesDataset, export_soundspaces


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("soundspaces")
    counts = export_soundspaces(
        "tiny", out, splits=("val",), sounds=("heard",), max_episodes=2, views=True
    )
    assert counts["episodes"] == 2 and counts["rirs"] > 0
    return out


def test_layout(exported):
    assert (exported / "datasets/audionav/tiny/v1/val_telephone/val_telephone.json.gz").is_file()
    scenes = sorted(p.name for p in (exported / "metadata/tiny").iterdir())
    for s in scenes:
        assert (exported / "metadata/tiny" / s / "points.txt").is_file()
        assert any((exported / "binaural_rirs/tiny" / s / "90").glob("*_*.wav"))
    assert (exported / "sounds/1s_all/telephone.wav").is_file()


def test_round_trip_graph_episodes_and_audio(exported, monkeypatch):
    tiny = ProceduralDataset(get_family("tiny"))
    with_pickle = SoundSpacesDataset.from_spec(f"soundspaces:{exported}", allow_pickle=True)
    original = tiny.episodes("val", "heard")[:2]
    read = with_pickle.episodes("val", "heard")
    assert read == original
    for e in read:
        a, b = tiny.scene(e.scene_id).graph, with_pickle.scene(e.scene_id).graph
        assert np.allclose(a.positions, b.positions) and np.array_equal(a.neighbors, b.neighbors)

    # Without opting in, no pickle is ever opened.
    def refuse(*args, **kwargs):
        raise AssertionError("a pickle was loaded without allow_pickle")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    plain = SoundSpacesDataset.from_spec(f"soundspaces:{exported}")
    for e in read:
        a, b = tiny.scene(e.scene_id).graph, plain.scene(e.scene_id).graph
        assert np.allclose(a.positions, b.positions)
        assert set(map(tuple, a.edges())) <= set(map(tuple, b.edges()))  # lattice: a superset

    env_a = AudioGoalEnv(dataset="tiny", split="val", visual="none")
    env_b = AudioGoalEnv(dataset=f"soundspaces:{exported}", split="val", visual="none")
    for episode_id in ("0", "1"):
        obs_a, info_a = env_a.reset(options={"episode_id": episode_id})
        obs_b, info_b = env_b.reset(options={"episode_id": episode_id})
        assert info_a["geodesic_distance"] == info_b["geodesic_distance"]
        for _ in range(6):
            assert np.allclose(obs_a["spectrogram"], obs_b["spectrogram"], atol=1e-5)
            action = oracle_action(env_a.core, 0)
            obs_a, *_ = env_a.step(action)
            obs_b, *_ = env_b.step(action)


def test_views_need_the_pickle_opt_in(exported):
    with pytest.raises(ValueError, match="allow_pickle"):
        AudioGoalEnv(dataset=f"soundspaces:{exported}", split="val", visual="depth")
    env = AudioGoalEnv(
        dataset=f"soundspaces:{exported}", split="val", visual="depth", allow_pickle=True
    )
    ref = AudioGoalEnv(dataset="tiny", split="val", visual="depth")
    a, _ = env.reset(options={"episode_id": "1"})
    b, _ = ref.reset(options={"episode_id": "1"})
    assert np.array_equal(a["depth"], b["depth"])


def copy_small_parts(src, dst):
    for part in ("metadata", "datasets", "sounds"):
        shutil.copytree(src / part, dst / part)
    (dst / "binaural_rirs" / "tiny").mkdir(parents=True)
    return dst


def test_missing_and_malformed_files_are_named(exported, tmp_path):
    root = copy_small_parts(exported, tmp_path / "broken")
    scene = sorted(p.name for p in (root / "metadata/tiny").iterdir())[0]
    env = AudioGoalEnv(dataset=f"soundspaces:{root}", split="val", visual="none", audio=False)
    env.reset(seed=0)  # graph and episodes are enough without audio
    with pytest.raises(FileNotFoundError, match=r"RIR file .*\.wav does not exist"):
        AudioGoalEnv(dataset=f"soundspaces:{root}", split="val", visual="none").reset(seed=0)

    episodes = root / "datasets/audionav/tiny/v1/val_telephone/val_telephone.json.gz"
    episodes.write_bytes(gzip.compress(b"{not json"))
    with pytest.raises(ValueError, match="val_telephone.json.gz"):
        SoundSpacesDataset.from_spec(f"soundspaces:{root}").episodes("val", "heard")
    episodes.unlink()
    with pytest.raises(FileNotFoundError, match="val_telephone.json.gz"):
        SoundSpacesDataset.from_spec(f"soundspaces:{root}").episodes("val", "heard")

    points = root / "metadata/tiny" / scene / "points.txt"
    points.write_text("0\tnot-a-number\n")
    with pytest.raises(ValueError, match="points.txt"):
        SoundSpacesDataset.from_spec(f"soundspaces:{root}").scene(scene)
    points.unlink()
    with pytest.raises(FileNotFoundError, match="points.txt"):
        SoundSpacesDataset.from_spec(f"soundspaces:{root}").scene(scene)
    with pytest.raises(ValueError, match="metadata"):
        SoundSpacesDataset.from_spec(f"soundspaces:{tmp_path / 'nothing'}")
