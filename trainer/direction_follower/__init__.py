"""The Direction Follower baseline of SoundSpaces (Chen et al., ECCV 2020, Sec. 5).

A direction-of-arrival (DoA) predictor, SoundSpaces' AudioCNN with a direction head and a stop
head, is trained with supervision from the simulator's geometry; the agent then repeatedly
predicts the DoA, sets a waypoint ``K`` metres along it, walks towards it with the graph planner
and calls STOP when the stop classifier says it stands on the goal.

Three choices go beyond that description; all three come from this simulator's head, a sphere
(sim/binaural.py), on which a source and its front/back mirror image sound the same:

* the direction head classifies 36 bins instead of regressing (cos, sin): one look leaves
  front and back undecided, which a classifier states with two modes while a regression
  averages them into a sideways vector;
* a DoA fix takes two looks: the agent turns 90 degrees towards the sound's side and listens
  again; the mirror axis turns with the head, so the product of the two distributions keeps
  the true direction (one turn per fix);
* between fixes the agent re-aims its waypoint on every step from the current look, keeping
  the front/back mode nearer its previous estimate. Walking to a fixed waypoint K metres out
  makes the lattice planner's L-shaped paths circle a goal they never step on.

The stop head is queried on every step for the same reason. On tiny val (500 episodes) a
fixed waypoint from one look gives SR 0.59 / SPL 0.33, from two looks 0.75 / 0.59, and the
re-aimed waypoint 0.90 / 0.70 (one predictor, STOP above 0.5).
"""

from .agent import direction_follower_policy, run_direction_follower
from .labels import DoASamples, direction_of_arrival, doa_labels, relative_angle, sample_doa_data
from .predictor import (
    DirectionPredictor,
    bin_centres,
    doa_metrics,
    train_direction_predictor,
    world_log_probs,
)

__all__ = [
    "DirectionPredictor",
    "DoASamples",
    "bin_centres",
    "direction_follower_policy",
    "direction_of_arrival",
    "doa_labels",
    "doa_metrics",
    "relative_angle",
    "run_direction_follower",
    "sample_doa_data",
    "train_direction_predictor",
    "world_log_probs",
]
