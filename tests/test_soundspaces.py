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
    assert np.allclose(a["depth"], b["depth"], atol=1e-6)  # written in metres, read / 10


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


def test_raw_habitat_observations_are_converted_as_soundspaces_sensors_do(exported, tmp_path):
    """A pickle in habitat-sim's raw format, built by hand: RGBA uint8 and depth in metres,
    some beyond the sensor's 10 m. SoundSpaces serves rgb[..., :3] and clip(d, 0, 10) / 10."""
    root = copy_small_parts(exported, tmp_path / "data")
    shutil.copytree(exported / "binaural_rirs", root / "binaural_rirs", dirs_exist_ok=True)
    scene = sorted(p.name for p in (root / "metadata/tiny").iterdir())
    poses = {}
    for name in scene:
        count = len((root / "metadata/tiny" / name / "points.txt").read_text().splitlines())
        for node in range(count):
            for rotation in (0, 90, 180, 270):
                depth = np.full((128, 128), 3.0, dtype=np.float32)
                depth[:, 64:] = 15.0  # beyond the sensor's range
                rgba = np.zeros((128, 128, 4), dtype=np.uint8)
                rgba[..., 0], rgba[..., 3] = node % 256, 255
                poses[(node, rotation)] = {"rgb": rgba, "depth": depth}
        out = root / "scene_observations/tiny" / f"{name}.pkl"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(pickle.dumps(poses))
        poses = {}
    # The folder that holds data/ is accepted too, as a SoundSpaces checkout is laid out.
    env = AudioGoalEnv(
        dataset=f"soundspaces:{tmp_path}", split="val", visual="both", allow_pickle=True
    )
    obs, _ = env.reset(options={"episode_id": "0"})
    assert obs["rgb"].shape == (128, 128, 3) and obs["rgb"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    assert np.allclose(obs["depth"][:, :64], 0.3) and np.all(obs["depth"][:, 64:] == 1.0)

    # A frame of the wrong shape names the file and the pose.
    bad = root / "scene_observations/tiny" / f"{scene[0]}.pkl"
    frames = pickle.loads(bad.read_bytes())
    for pose in frames:
        frames[pose]["rgb"] = frames[pose]["rgb"][:, :, :2]
    bad.write_bytes(pickle.dumps(frames))
    env = AudioGoalEnv(dataset=f"soundspaces:{root}", split="val", visual="rgb", allow_pickle=True)
    with pytest.raises(ValueError, match=rf"{scene[0]}\.pkl at \(\d+, \d+\): rgb has shape"):
        for e in env.core.fixed_episodes:
            if e.scene_id == scene[0]:
                env.reset(options={"episode_id": e.episode_id})
