"""Metric formulas on hand-made trajectories, and the reference agents on the fixed episodes."""

import numpy as np
import pytest

from trainer.sim.agents import run_agent
from trainer.sim.metrics import sna, soft_spl, spl


def test_metric_formulas_on_hand_made_trajectories():
    # Straight to the goal: 4 m geodesic, 4 m walked, n* = 9 actions, 9 taken.
    assert spl(True, 4.0, 4.0) == 1.0 and sna(True, 9, 9) == 1.0 and soft_spl(0.0, 4.0, 4.0) == 1.0
    # A detour: 6 m walked and 14 actions for the same episode.
    assert spl(True, 4.0, 6.0) == pytest.approx(4 / 6)
    assert sna(True, 9, 14) == pytest.approx(9 / 14)
    # Stopped 1 m short after walking 5 m: SPL and SNA are 0, SoftSPL keeps the progress.
    assert spl(False, 4.0, 5.0) == 0.0 and sna(False, 9, 12) == 0.0
    assert soft_spl(1.0, 4.0, 5.0) == pytest.approx(0.75 * 4 / 5)
    # Walked away: no progress, SoftSPL 0 (never negative).
    assert soft_spl(6.0, 4.0, 2.0) == 0.0


def summary(infos):
    return {k: float(np.mean([i[k] for i in infos])) for k in ("success", "spl", "sna")}


@pytest.mark.parametrize("dataset", ["replica-like", "mp3d-like", "tiny"])
def test_shortest_path_agent_is_perfect_on_val(dataset):
    infos = run_agent("oracle", dataset=dataset, split="val")
    assert len(infos) == 500
    assert len({i["episode_id"] for i in infos}) == 500
    assert summary(infos) == {"success": 1.0, "spl": 1.0, "sna": 1.0}


# The paper's Random row: SR 18.5 % (Replica), 9.1 % (MP3D); measured here 20.8 % and 9.0 %
# on val (docs/SIMULATOR.md). The bands below are that value within a factor of ~1.5.
@pytest.mark.parametrize(
    "dataset,paper_sr,low,high",
    [("replica-like", 0.185, 0.12, 0.28), ("mp3d-like", 0.091, 0.06, 0.14)],
)
def test_random_agent_lands_near_the_papers_random_row(dataset, paper_sr, low, high):
    infos = run_agent("random", dataset=dataset, split="val", seed=0)
    s = summary(infos)
    assert low <= s["success"] <= high, s
    assert 0 < s["spl"] < s["success"] and 0 < s["sna"] < s["spl"]
