"""A run's ETA (trainer/time_left.py): the work still to do at the rates measured, on a clock
the test sets."""

import pytest

from trainer.console_sink import ConsoleSink
from trainer.time_left import TimeLeft, duration_text, val_check_due


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def study_like(clock: Clock) -> TimeLeft:
    """10 updates of 64 frames, a val check of 100 episodes every 5th, a final test and two
    probes of 300 episodes each."""
    return TimeLeft(10, 5, 100, [300, 300, 300], 64, now=clock)


def test_nothing_is_said_before_an_update_is_timed():
    left = study_like(Clock())
    assert left.seconds() is None  # not started
    left.at(0)
    assert left.seconds() is None  # started, nothing measured


def test_before_any_evaluation_an_episode_costs_its_training_steps():
    left = study_like(Clock())
    left.at(0)
    left.trained(1, 2.0, episode_steps=50)
    per_episode = 2.0 / 64 * 50  # a training frame's time x the episodes' mean length
    updates, checks, final = 9 * 2.0, 2 * 100, 900  # checks of updates 5 and 10
    assert left.seconds() == pytest.approx(updates + (checks + final) * per_episode)
    left.trained(2, 4.0)  # the mean of the updates timed; the last known episode length
    assert left.seconds() == pytest.approx(8 * 3.0 + (checks + final) * 3.0 / 64 * 50)


def test_a_val_check_is_timed_by_its_own_episodes_and_then_times_the_rest():
    clock = Clock()
    left = study_like(clock)
    left.at(4)
    clock.t = 10.0
    left.trained(5, 3.0, episode_steps=40)
    # Update 5's val check is still to come, then update 10's.
    assert left.seconds() == pytest.approx(5 * 3.0 + (2 * 100 + 900) * 3.0 / 64 * 40)
    left.begin("val", 100)
    clock.t = 11.0
    left.played(5)  # under a tenth of its episodes: still the first guess
    assert left.seconds() == pytest.approx(95 * 1.875 + 5 * 3.0 + (100 + 900) * 1.875)
    clock.t = 14.0
    left.played(20)  # 4 s for 20 episodes: 0.2 s each
    assert left.seconds() == pytest.approx(80 * 0.2 + 5 * 3.0 + (100 + 900) * 0.2)
    clock.t = 30.0
    left.played(100)  # 20 s for 100
    clock.t = 99.0  # the time after the last episode is not the check's
    assert left.seconds() == pytest.approx(5 * 3.0 + (100 + 900) * 0.2)
    left.trained(6, 3.0)  # the check's rate is kept for the evaluations to come
    assert left.seconds() == pytest.approx(4 * 3.0 + (100 + 900) * 0.2)


def test_the_final_evaluation_counts_down_its_phases_and_ends_at_zero():
    clock = Clock()
    left = study_like(clock)
    left.at(9)
    left.trained(10, 3.0, episode_steps=40)
    left.begin("val", 100)
    clock.t = 10.0
    left.played(100)  # 0.1 s an episode
    assert left.seconds() == pytest.approx(900 * 0.1)  # no training, no check left
    left.begin("final", 300, index=0)
    clock.t = 70.0
    left.played(150)  # the test: 0.4 s an episode, its probes at all phases' rate
    # (the val check weighted half as much as the test)
    assert left.seconds() == pytest.approx(150 * 0.4 + 600 * (5 + 60) / (50 + 150))
    clock.t = 130.0
    left.played(300)
    left.begin("final", 300, index=1)  # a probe: at the rate of the val check and the test
    assert left.seconds() == pytest.approx(600 * (5 + 120) / (50 + 300))
    left.begin("final", 300, index=2)
    clock.t = 250.0
    left.played(300)
    assert left.seconds() == 0.0


def test_kept_draws_are_counted_but_not_timed():
    """A resumed final evaluation reports its kept draws at once: they must not make its
    episodes look free."""
    clock = Clock()
    left = study_like(clock)
    left.at(10)
    left.begin("final", 300, index=0)
    left.kept(200)
    left.played(200)
    assert left.seconds() is None  # nothing timed yet in this process
    clock.t = 50.0
    left.played(250)  # 50 s for the 50 episodes played
    assert left.seconds() == pytest.approx(50 * 1.0 + 600 * 1.0)


def test_a_run_resumed_in_its_last_val_check_counts_it_and_the_final_evaluation():
    """A run stopped during its final evaluation resumes with the last update's check to do
    again (then the final phases, their kept draws not played again)."""
    clock = Clock()
    left = study_like(clock)
    left.at(10, check_pending=True)
    assert left.seconds() is None  # nothing timed in this process yet
    left.begin("val", 100)
    clock.t = 10.0
    left.played(50)
    assert left.seconds() == pytest.approx(50 * 0.2 + 900 * 0.2)
    early = study_like(clock)
    early.at(5, check_pending=True)
    early.begin("val", 100)
    clock.t = 20.0
    early.played(100)
    assert early.seconds() is None  # its updates to come are not timed yet
    early.trained(6, 2.0)
    assert early.seconds() == pytest.approx(4 * 2.0 + (100 + 900) * 0.1)


@pytest.mark.parametrize(
    ("update", "every", "checks"),
    [(0, 5, 2), (4, 5, 2), (5, 5, 1), (9, 5, 1), (10, 5, 0), (0, 4, 3), (8, 4, 1), (0, 0, 1)],
)
def test_val_checks_still_to_come(update, every, checks):
    """Every ``eval_interval``-th update and always the last (of 10)."""
    assert TimeLeft(10, every, 1, [], 1).checks_after(update) == checks
    # the same rule as the one train() checks by after each update
    assert sum(val_check_due(u, 10, every) for u in range(update + 1, 11)) == checks


def test_bad_phase_kind_is_refused():
    with pytest.raises(ValueError, match="'val' or 'final'"):
        study_like(Clock()).begin("test", 10)


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(None, "—"), (0.4, "< 1s"), (0, "0s"), (45.4, "45s"), (725, "12m 5s"),
     (3720, "1h 2m"), (49 * 3600, "2d 1h")],
)  # fmt: skip
def test_durations_read_as_the_dashboard_writes_them(seconds, text):
    assert duration_text(seconds) == text


def test_the_run_log_s_summary_says_the_time_left():
    import io

    out = io.StringIO()
    sink = ConsoleSink(out, summary_seconds=0)
    sink.set_status("running", phase="training", eta_seconds=None)
    sink.log_scalars(1, 64, {"perf/fps": 100.0})
    sink.set_status("running", phase="training", eta_seconds=3720.0)
    sink.log_scalars(2, 128, {"perf/fps": 100.0})
    first, second = (line[9:] for line in out.getvalue().splitlines()[1:])
    assert first == "update 1 (64 frames): 100 frames/s"
    assert second == "update 2 (128 frames): 100 frames/s · 1h 2m left"


@pytest.mark.parametrize(
    ("fields", "phases"),
    [({"test_episodes": 3, "test_draws": 2, "probe": "shuffle"}, [6, 6, 6]),
     ({"test_episodes": 3, "test_draws": 1, "probe": "none"}, [3]),
     ({"test_episodes": 0, "probe": "none"}, [])],
)  # fmt: skip
def test_a_run_s_final_phases_are_the_test_and_each_probe(fields, phases):
    from trainer.presets import preset_config
    from trainer.train import _final_episodes, final_blanks, time_left

    config = preset_config("smoke", **fields)
    assert _final_episodes(config) == phases
    assert final_blanks(config) == (None, "audio", "visual")[: len(phases)]
    assert time_left(config).final_episodes == phases
