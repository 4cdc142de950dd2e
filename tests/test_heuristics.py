"""The Direction Follower: its DoA labels on hand-made rooms, a briefly trained predictor on
"tiny", and the agent against the random one on tiny's val episodes."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from trainer.direction_follower import (
    DirectionPredictor,
    direction_of_arrival,
    doa_labels,
    doa_metrics,
    relative_angle,
    run_direction_follower,
    sample_doa_data,
    train_direction_predictor,
    world_log_probs,
)
from trainer.sim.acoustics import AcousticModel
from trainer.sim.agents import run_agent
from trainer.sim.floorplan import custom_plan

FS = 16000


def wrap(angle: float) -> float:
    return math.remainder(angle, 2 * math.pi)


def test_doa_of_a_source_in_sight_is_its_bearing():
    model = AcousticModel(custom_plan([(0, 0, 10, 8)], grid=0.5), FS)
    source, receiver = np.array([1.25, 1.25]), np.array([3.75, 2.75])
    d = direction_of_arrival(model, source, receiver)
    bearing = math.atan2(*(source - receiver)[::-1])  # plan frame: x east, y north
    assert math.atan2(d[1], d[0]) == pytest.approx(bearing, abs=1e-9)
    # Heading k faces 90 * (k + 1) degrees in the plan frame; left of it is positive.
    for k in range(4):
        expected = wrap(bearing - math.radians(90 * (k + 1)))
        assert relative_angle(d, k) == pytest.approx(expected, abs=1e-9)
    # Facing north (k = 0) the source (south-west) is behind on the left: 121 degrees.
    assert math.degrees(relative_angle(d, 0)) == pytest.approx(121.0, abs=0.1)


def test_doa_of_an_occluded_source_points_to_the_door():
    # Two 3 m x 4 m rooms side by side; the door is centred on the shared wall x = 3.
    plan = custom_plan([(0, 0, 6, 8), (6, 0, 12, 8)], doors=[(0, 1)], grid=0.5)
    (door,) = plan.doors
    model = AcousticModel(plan, FS)
    source, receiver = np.array([0.75, 0.75]), np.array([3.75, 0.25])  # both off the door
    kinds = model.paths(source, receiver)[0].kind
    assert "direct" not in kinds and "diffracted" in kinds
    d = direction_of_arrival(model, source, receiver)
    assert d[0] < 0  # towards the wall between them ...
    y_at_wall = receiver[1] + d[1] * (door.line - receiver[0]) / d[0]
    assert door.lo <= y_at_wall <= door.hi  # ... through the door's opening
    straight = math.atan2(*(source - receiver)[::-1])
    assert abs(wrap(math.atan2(d[1], d[0]) - straight)) > math.radians(45)


def test_doa_labels_need_a_procedural_dataset():
    with pytest.raises(ValueError, match="procedural"):
        doa_labels(SimpleNamespace(name="soundspaces:/data"), "scene", 0, np.arange(3))


def test_a_heading_is_a_quarter_shift_of_the_bins():
    probs = np.zeros((4, 36))
    probs[:, 3] = 1.0  # 30 degrees to the left of each heading
    world = world_log_probs(probs, np.arange(4)).argmax(-1) * 10
    assert world.tolist() == [(30 + 90 * (k + 1)) % 360 for k in range(4)]


def test_training_is_deterministic_and_a_saved_predictor_predicts_the_same(tmp_path):
    counts: dict[str, list[int]] = {}

    def progress(label: str, total: int):
        counts[label] = [0, total]
        return lambda k: counts[label].__setitem__(0, counts[label][0] + k)

    a = train_direction_predictor("tiny", num_nodes=8, epochs=2, seed=3, progress=progress)
    b = train_direction_predictor("tiny", num_nodes=8, epochs=2, seed=3)
    assert counts == {"DoA samples": [8, 8], "epochs": [2, 2]}
    for pa, pb in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(pa, pb)
    a.save(tmp_path / "doa.pt")
    c = DirectionPredictor.load(tmp_path / "doa.pt")
    x = np.random.default_rng(0).random((5, 65, 26, 2), dtype=np.float32)
    for pa, pc in zip(a.predict(x), c.predict(x), strict=True):
        np.testing.assert_array_equal(pa, pc)
    assert c.training_stats["samples"] == 32


@pytest.fixture(scope="module")
def predictor():
    # 1,600 samples, 4 epochs: about 15 s on one core.
    torch.set_num_threads(1)
    return train_direction_predictor("tiny", num_nodes=400, epochs=4, seed=0, lr=1e-3)


def test_predictor_hears_direction_and_goal_on_unseen_scenes(predictor):
    metrics = doa_metrics(predictor, sample_doa_data("tiny", "val", num_nodes=100, seed=1))
    # Measured 27 (folded) and 31 degrees (two looks), 27-33 and 31-32 over seeds 0-3; chance is
    # 45 and 90.
    assert metrics["doa_error_folded_deg"] < 38
    assert metrics["doa_error_two_looks_deg"] < 45
    # One look cannot tell front from back on a spherical head: about 60 degrees.
    assert metrics["doa_error_deg"] > metrics["doa_error_two_looks_deg"]
    # Stop: measured recall 1.0 and no false alarm (0.9-1.0 and < 1 % over seeds); a balanced
    # accuracy of 0.5 is chance.
    assert (metrics["stop_recall"] + 1 - metrics["stop_false_alarm"]) / 2 > 0.85


def test_direction_follower_beats_the_random_agent(predictor):
    infos = run_direction_follower("tiny", split="val", num_episodes=60, predictor=predictor)
    random = run_agent("random", dataset="tiny", split="val", num_episodes=60)
    assert [i["episode_id"] for i in infos] == [i["episode_id"] for i in random]
    sr = np.mean([i["success"] for i in infos])
    spl = np.mean([i["spl"] for i in infos])
    random_sr = np.mean([i["success"] for i in random])
    # Measured SR 0.85, SPL 0.63 (SR 0.73-0.85 over seeds 0-3) against the random agent's 0.25.
    assert sr > random_sr + 0.3 and spl > 0.4
