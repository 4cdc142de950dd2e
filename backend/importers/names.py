"""Their names, ours: how the SoundSpaces ``ss_baselines`` trainers' TensorBoard tags, stats
files and train.log map to the metric keys of the dashboard's catalog (trainer/tracking.py
METRICS) and to episode fields. docs/TRACKING.md shows the same table.

A tag outside the table keeps its own name (a TensorBoard import keeps every tag's own name);
a name longer than a metric key's 100 characters is cut to them, with a note.
"""

from __future__ import annotations

import re

from ..ingest import MAX_KEY, shown

# Training curves, x = frames (count_steps). av_nav's PPO trainer writes the Environment/ and
# capitalised Policy/ tags; its DD-PPO trainer and SAVi write Metrics/ and lower-case Policy/.
TRAIN_TAGS: dict[str, str] = {
    "Environment/Reward": "train/return",
    "Environment/SPL": "train/spl",
    "Environment/Episode_length": "train/episode_length",
    "Metrics/reward": "train/return",
    "Metrics/spl": "train/spl",
    "Metrics/success": "train/success",
    "Metrics/sna": "train/sna",
    "Metrics/softspl": "train/softspl",
    "Policy/Value_Loss": "loss/value",
    "Policy/Action_Loss": "loss/policy",
    "Policy/Entropy": "loss/entropy",
    "Policy/Learning_Rate": "ppo/lr",
    "Policy/value_loss": "loss/value",
    "Policy/policy_loss": "loss/policy",
    "Policy/entropy_loss": "loss/entropy",  # dist_entropy: the policy's entropy, as ours
    "Policy/learning_rate": "ppo/lr",
}
# Other Metrics/<measure> tags (distance_to_goal, na, ...) become train/<measure>.
TRAIN_PREFIX = "Metrics/"
# Evaluation curves ``{EVAL.SPLIT}/{measure}``, x = checkpoint index; EVAL.SPLIT is the
# dataset split's name (val, val_telephone, val_multiple_unheard, test_...).
EVAL_TAG = re.compile(r"^(?P<split>(?P<base>val|test)(?:_[A-Za-z0-9_]+)?)/(?P<measure>[^/]+)$")
EVAL_MEASURES: dict[str, str] = {
    "spl": "spl",
    "success": "sr",
    "sna": "sna",
    "softspl": "softspl",
}  # other measures (reward, distance_to_goal, na, ...) keep their name under the split
# train.log: habitat's logger lines ``update: N\tfps: F`` and ``update: N\t...frames: F``.
LOG_FPS_KEY = "perf/fps"
LOG_FPS = re.compile(r"update: (\d+)\s+fps: ([-+0-9.eE]+|nan|inf)")
LOG_FRAMES = re.compile(r"update: (\d+)\s.*\bframes: (\d+)(?:\.0*)?\b")
# The run's config dump (``config: ...``, yacs' YAML): top-level settings read from it.
LOG_CONFIG = {"SEED": "seed", "TRAINER_NAME": "trainer"}
# {EVAL.SPLIT}_stats_{SEED}.json: one evaluation, per episode ("<scene path>,<episode id>")
# the measures of its end; fields kept in our episodes table, by their name there.
STATS_FILE = re.compile(
    r"^(?P<split>(?P<base>val|test|train)(?:_[A-Za-z0-9_]+?)?)_stats_"
    r"(?P<seed>\d+)\.json$"
)
STATS_FIELDS: dict[str, str] = {
    "success": "success",
    "spl": "spl",
    "softspl": "softspl",
    "sna": "sna",
    "distance_to_goal": "distance_to_goal",
    "geodesic_distance": "geodesic_distance",
    "na": "num_steps",  # actions taken, STOP included
    "num_action": "num_action",
    "collisions": "collisions",
}
STATS_WHOLE = ("num_steps", "num_action", "collisions")  # counts: whole numbers


def train_key(tag: str) -> str:
    """Our key of a training tag (its own name when the table does not know it)."""
    if tag in TRAIN_TAGS:
        return TRAIN_TAGS[tag]
    if tag.startswith(TRAIN_PREFIX) and "/" not in tag[len(TRAIN_PREFIX) :]:
        return "train/" + tag[len(TRAIN_PREFIX) :]
    return tag


def eval_key(split: str, measure: str) -> str:
    """Our key of an evaluation curve of ``split`` (val, or val_telephone when two val splits
    are in one folder)."""
    return f"{split}/{EVAL_MEASURES.get(measure, measure)}"


def sounds_of_split(split: str) -> str | None:
    """What a SoundSpaces split's name says of its sounds: *_unheard -> unheard, *_telephone
    (the one sound training heard) -> heard, else nothing."""
    if "unheard" in split:
        return "unheard"
    if "telephone" in split or "heard" in split:
        return "heard"
    return None


class Keys:
    """Stored key per tag, through ``mapping`` and cut to MAX_KEY characters; a cut that would
    make two tags one key keeps the first tag's points only. ``notes`` says what was cut."""

    def __init__(self, mapping=None):
        self._mapping = mapping
        self._keys: dict[str, str | None] = {}
        self._owner: dict[str, str] = {}
        self.notes: list[str] = []

    def __call__(self, tag: str) -> str | None:
        try:
            return self._keys[tag]
        except KeyError:
            pass
        key = self._mapping(tag) if self._mapping else tag
        if not key or "\x00" in key:
            self.notes.append(f"tag {shown(tag)}: not a usable metric key, not imported")
            key = None
        elif len(key) > MAX_KEY:
            cut = key[:MAX_KEY]
            if cut in self._owner and self._owner[cut] != tag:
                self.notes.append(
                    f"tag {shown(tag)}: longer than {MAX_KEY} characters and the same as "
                    f"{shown(self._owner[cut])} in its first {MAX_KEY}: not imported"
                )
                key = None
            else:
                self.notes.append(
                    f"tag {shown(tag)}: longer than {MAX_KEY} characters, stored as its "
                    f"first {MAX_KEY}"
                )
                key = cut
        if key is not None:
            self._owner.setdefault(key, tag)
        self._keys[tag] = key
        return key
