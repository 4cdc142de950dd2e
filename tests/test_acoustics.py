"""Physics targets of the hearing model (docs/SIMULATOR.md, Physics targets) on hand-made rooms."""

import numpy as np
import pytest
import scipy.signal as ss

from trainer.sim.acoustics import (
    AcousticModel,
    band_masks,
    kurze_anderson_db,
    segments_cross,
)
from trainer.sim.binaural import SPEED_OF_SOUND, woodworth_itd
from trainer.sim.floorplan import custom_plan
from trainer.sim.materials import BANDS

FS = 44100


@pytest.fixture(scope="module")
def hall():
    """A 20 m x 20 m hall: reflections arrive long after the direct sound."""
    return AcousticModel(custom_plan([(0, 0, 40, 40)], grid=0.5, height=3.0), FS, seed=1)


def source_at(listener, azimuth_deg, distance=2.0):
    """Heading 0 faces +y; positive azimuth is to the listener's left (-x)."""
    a = np.deg2rad(azimuth_deg)
    return listener + distance * np.array([-np.sin(a), np.cos(a)])


def direct_window(rir, distance, before=40, after=60):
    i0 = int(distance / SPEED_OF_SOUND * FS)
    return rir[:, i0 - before : i0 + after].astype(np.float64)


def itd_of(window, up=16):
    left, right = (ss.resample(x, len(x) * up) for x in window)
    xc = np.correlate(right, left, "full")
    return (np.argmax(xc) - (len(left) - 1)) / (FS * up)  # > 0: the left ear leads


def ild_2_6k(window):
    spec = np.abs(np.fft.rfft(window, 4096, axis=1)) ** 2
    f = np.fft.rfftfreq(4096, 1 / FS)
    band = (f >= 2000) & (f <= 6000)
    return 10 * np.log10(spec[0, band].sum() / spec[1, band].sum())


LISTENER = np.array([10.0, 10.0])


@pytest.mark.parametrize("azimuth,woodworth_us", [(30, 261), (60, 488), (90, 656)])
def test_itd_follows_woodworth_and_is_antisymmetric(hall, azimuth, woodworth_us):
    assert woodworth_itd(np.deg2rad(azimuth)) * 1e6 == pytest.approx(woodworth_us, abs=1)
    left = itd_of(direct_window(hall.rir(source_at(LISTENER, azimuth), LISTENER, (0,))[0], 2.0))
    right = itd_of(direct_window(hall.rir(source_at(LISTENER, -azimuth), LISTENER, (0,))[0], 2.0))
    assert left * 1e6 == pytest.approx(woodworth_us, rel=0.10)
    assert right == pytest.approx(-left, abs=1.0 / (FS * 16) * 2)


def test_ild_points_at_the_source_and_grows_with_angle(hall):
    ilds = {}
    for az in (-90, -60, -30, 0, 30, 60, 90):
        rir = hall.rir(source_at(LISTENER, az), LISTENER, (0,))[0]
        ilds[az] = ild_2_6k(direct_window(rir, 2.0))
    assert abs(ilds[0]) < 0.5
    assert 0 < ilds[30] < ilds[60] < ilds[90]  # louder in the ear facing the source
    for az in (30, 60, 90):
        assert ilds[-az] == pytest.approx(-ilds[az], abs=0.2)
    assert ilds[90] > 10


def test_onset_delay_is_path_length_over_c(hall):
    for distance in (1.5, 4.0, 7.0):
        src = LISTENER + np.array([0.0, distance])  # straight ahead: no ITD
        rir = hall.rir(src, LISTENER, (0,))[0]
        onset = np.argmax(np.abs(rir[0]) > 0.2 * np.abs(rir[0]).max())
        assert onset / FS == pytest.approx(distance / SPEED_OF_SOUND, abs=2e-4)


def t30(x):
    edc = np.cumsum((x**2)[::-1])[::-1]
    db = 10 * np.log10(edc / edc[0])
    i5, i35 = np.argmax(db <= -5), np.argmax(db <= -35)
    slope = np.polyfit(np.arange(i5, i35) / FS, db[i5:i35], 1)[0]
    return -60 / slope


@pytest.mark.parametrize("floor,wall", [("wood-floor", "plaster"), ("carpet", "wood-panel")])
def test_t30_matches_eyring_per_octave(floor, wall):
    plan = custom_plan([(0, 0, 12, 10)], grid=0.5, height=2.7, floor=floor, wall=wall)
    model = AcousticModel(plan, FS, seed=3, length=2 * FS)  # 2 s: the decay is not truncated
    rir = model.rir(np.array([1.2, 1.3]), np.array([4.3, 3.8]), (0,))[0, 0].astype(np.float64)
    eyring = model.rooms[0].t60
    for b in range(1, 6):  # 250 Hz - 4 kHz
        fc = BANDS[b]
        sos = ss.butter(4, [fc / np.sqrt(2), fc * np.sqrt(2)], btype="band", fs=FS, output="sos")
        assert t30(ss.sosfiltfilt(sos, rir)) == pytest.approx(eyring[b], rel=0.15), f"{fc} Hz"


def test_energy_falls_with_every_door():
    rooms = [(0, 0, 8, 8), (8, 0, 16, 8), (16, 0, 24, 8), (24, 0, 32, 8)]
    plan = custom_plan(rooms, doors=[(0, 1), (1, 2), (2, 3)], grid=0.5, height=2.7)
    model = AcousticModel(plan, FS, seed=1)
    src = np.array([2.0, 2.0])
    energy = []
    for k in range(4):
        rir = model.rir(src, np.array([k * 4.0 + 2.5, 2.0]), (0,))[0].astype(np.float64)
        energy.append(10 * np.log10((rir**2).sum()))
    drops = -np.diff(energy)
    assert (drops > 3.0).all(), energy  # several dB lost at each door
    assert energy[0] - energy[3] > 15


def test_identical_inputs_give_identical_rirs():
    plan = custom_plan([(0, 0, 8, 8), (8, 0, 16, 8)], doors=[(0, 1)])
    a = AcousticModel(plan, 16000, seed=7).rir(np.array([1.0, 1.0]), np.array([6.0, 3.0]))
    b = AcousticModel(plan, 16000, seed=7).rir(np.array([1.0, 1.0]), np.array([6.0, 3.0]))
    assert a.shape == (4, 2, 16000) and a.dtype == np.float32
    assert np.array_equal(a, b)
    # A different listener heading changes the binaural cues, not the energy much.
    assert not np.array_equal(a[0], a[1])


def test_one_heading_at_a_time_equals_all_headings_at_once():
    # The model keeps arrivals and tail of recent positions: the order of requests and what
    # was asked before must not change a RIR.
    plan = custom_plan([(0, 0, 8, 8), (8, 0, 16, 8)], doors=[(0, 1)])
    src, rcv = np.array([1.0, 1.0]), np.array([6.0, 3.0])
    whole = AcousticModel(plan, 16000, seed=7).rir(src, rcv)
    model = AcousticModel(plan, 16000, seed=7)
    for h in (2, 0, 3, 1):
        model.rir(np.array([12.0, 2.0]), rcv, [h])  # another source in between
        assert np.array_equal(model.rir(src, rcv, [h])[0], whole[h])


def test_image_sources_of_order_one_and_two_in_a_box():
    # Source and listener in one 4 x 6 x 2.7 m room: 6 first-order images (4 walls, floor,
    # ceiling) and 18 second-order ones (two reflections on distinct surfaces or twice on the
    # walls of one axis); each image's path is the distance from the mirrored source.
    plan = custom_plan([(0, 0, 8, 12)], grid=0.5, height=2.7)
    model = AcousticModel(plan, 16000, seed=1)
    src, rcv = np.array([1.0, 2.0]), np.array([2.6, 4.5])
    paths, _ = model.paths(src, rcv)
    kinds = paths.kind
    assert kinds[0] == "direct" and kinds.count("image1") == 6 and kinds.count("image2") == 18
    half = plan.wall_thickness / 2
    x0 = half
    mirrored = np.array([2 * x0 - src[0], src[1], 1.5])  # the image in the x = x0 wall
    expected = np.linalg.norm(mirrored - np.array([rcv[0], rcv[1], 1.5]))
    lengths = paths.length[[k == "image1" for k in kinds]]
    assert np.isclose(lengths, expected).sum() == 1
    floor_image = np.linalg.norm([src[0] - rcv[0], src[1] - rcv[1], 3.0])  # z: 1.5 -> -1.5
    assert np.isclose(lengths, floor_image).sum() == 1
    assert (paths.length[1:] > paths.length[0]).all()
    assert np.allclose(np.linalg.norm(paths.direction, axis=1), 1.0)


def test_occluded_sound_goes_around_through_the_door():
    plan = custom_plan([(0, 0, 8, 8), (8, 0, 16, 8)], doors=[(0, 1)])
    model = AcousticModel(plan, 16000, seed=1)
    src, rcv = np.array([3.75, 0.75]), np.array([4.25, 0.75])  # 0.5 m apart, wall between
    paths, _ = model.paths(src, rcv)
    assert paths.kind[:2] == ["transmitted", "diffracted"]
    assert paths.length[1] > 2.0  # around through the door
    # Arrives from the door (ahead-left of a listener facing +y at y = 0.75, door above)
    assert paths.direction[1][1] > 0.5


def test_geometry_helpers():
    walls = np.array([[0.0, 0.0, 0.0, 2.0]])  # the wall x = 0, y in [0, 2]
    p = np.array([[-1.0, 1.0], [-1.0, 3.0], [0.0, -1.0], [0.0, 2.5]])
    q = np.array([[1.0, 1.0], [1.0, 3.0], [0.0, 3.0], [0.0, 4.0]])
    assert segments_cross(p, q, walls)[:, 0].tolist() == [True, False, True, False]
    masks = band_masks(4096, FS)
    assert np.allclose(masks.sum(axis=0), 1.0) and (masks >= -1e-12).all()
    loss = kurze_anderson_db(np.array([0.0, 0.05, 10.0]))
    assert loss[0] == pytest.approx(np.full(7, 5.0), abs=0.01)
    assert (np.diff(loss[1]) > 0).all()  # more loss at higher frequency
    assert loss[2].max() == pytest.approx(25.0)


def test_diffraction_goes_through_two_doors_in_a_row():
    """Three rooms in a row, source and listener low in the outer ones, doors in the middle:
    the shortest route bends at the near corner of each doorway (corners that see each other
    are joined; before the fix those were the only pairs left out, and no path was found)."""
    plan = custom_plan([(0, 0, 8, 8), (8, 0, 16, 8), (16, 0, 24, 8)], doors=[(0, 1), (1, 2)])
    model = AcousticModel(plan, 16000, seed=1)
    src, rcv = np.array([0.75, 0.25]), np.array([11.25, 0.25])
    paths, _ = model.paths(src, rcv)
    assert "diffracted" in paths.kind
    route = model._diffraction_route(src, rcv)
    corners = model.corners[route]
    doors = sorted(plan.doors, key=lambda d: d.line)
    assert len(route) == 2
    for corner, door in zip(corners, doors, strict=True):  # one bend in each doorway
        assert door.vertical and corner[0] == pytest.approx(door.line)
        assert door.lo <= corner[1] <= door.hi
    assert model.line_of_sight(corners[:1], corners[1:])[0] == 0  # the two corners see each other
    expected = (np.linalg.norm(corners[0] - src) + np.linalg.norm(corners[1] - corners[0])
                + np.linalg.norm(rcv - corners[1]))  # fmt: skip
    length = paths.length[paths.kind.index("diffracted")]
    assert length == pytest.approx(expected)
    low = doors[0].lo + 0.01  # the near (lower) corner of each door: the shortest way round
    assert corners[:, 1] == pytest.approx([low, low])


def spectrogram_ild(spectrogram: np.ndarray) -> float:
    """Level difference left minus right (dB) of a whole (65, T, 2) log1p spectrogram."""
    power = np.expm1(spectrogram.astype(np.float64)) ** 2
    return float(10 * np.log10(power[..., 0].sum() / power[..., 1].sum()))


@pytest.mark.parametrize("family", ["tiny", "replica-like", "mp3d-like"])
def test_ild_of_the_whole_spectrogram_mirrors_on_a_half_turn(family):
    """Facing the other way swaps the ears: the ILD flips sign, reverberant tail included
    (before the directional tail it was added identically to both headings)."""
    from trainer.sim.env import AudioGoalEnv

    env = AudioGoalEnv(dataset=family, split="val", visual="none")
    rng = np.random.default_rng(0)
    flips, occluded_flips = [], []
    for ep in env.core.fixed_episodes[:8]:
        scene = env.core.dataset.scene(ep.scene_id)
        model = env.core.dataset.acoustics(ep.scene_id)
        goal = scene.graph.positions[ep.goal]
        for node in rng.choice(scene.graph.num_nodes, 6, replace=False):
            x, y = scene.graph.positions[node]
            for heading in (0, 90):
                a = spectrogram_ild(
                    env.core.observation_at(ep.episode_id, x, y, heading)["spectrogram"]
                )
                b = spectrogram_ild(
                    env.core.observation_at(ep.episode_id, x, y, heading + 180)["spectrogram"]
                )
                if abs(a) > 1.0:
                    flips.append(np.sign(a) == -np.sign(b))
                    if model.line_of_sight(goal, np.array([x, y]))[0] > 0:
                        occluded_flips.append(np.sign(a) == -np.sign(b))
    assert len(flips) >= 20 and len(occluded_flips) >= 5, (len(flips), len(occluded_flips))
    assert np.mean(flips) >= 0.8 and np.mean(occluded_flips) >= 0.8, (
        np.mean(flips),
        np.mean(occluded_flips),
    )


def tail_only(model: AcousticModel, monkeypatch) -> AcousticModel:
    """The model with its discrete arrivals silenced: what is left of a RIR is the tail."""
    silent = np.zeros((4, 2, model.length), dtype=np.float32)
    monkeypatch.setattr(model, "_render_paths", lambda paths, headings: silent[: len(headings)])
    model.forget_recent()
    return model


def band_coherence(left, right, centre):
    masks = band_masks(len(left), FS)
    k = int(np.argmin(np.abs(BANDS - centre)))
    a, b = (np.fft.irfft(np.fft.rfft(x) * masks[k], len(x)) for x in (left, right))
    return float(np.dot(a, b) / np.sqrt(np.dot(a, a) * np.dot(b, b)))


def test_tail_is_decorrelated_between_the_ears_as_a_diffuse_field(hall, monkeypatch):
    model = tail_only(hall, monkeypatch)
    rir = model.rir(np.array([14.0, 12.0]), LISTENER, (0,))[0].astype(np.float64)
    late = rir[:, int(0.2 * FS) : int(0.8 * FS)]
    low, high = band_coherence(*late, 125), band_coherence(*late, 4000)
    assert low > 0.8 and abs(high) < 0.3, (low, high)  # sinc(k d): ~0.97 at 125 Hz, ~0 at 4 kHz


def test_early_tail_comes_from_the_door_that_leads_to_the_source(monkeypatch):
    """Listener in the east room facing north, source out of sight in the west room: the early
    tail is louder in the ear toward the door (left), and facing south swaps it."""
    plan = custom_plan([(0, 0, 8, 8), (8, 0, 16, 8)], doors=[(0, 1)])
    model = tail_only(AcousticModel(plan, FS, seed=1), monkeypatch)
    src, rcv = np.array([1.0, 0.75]), np.array([6.0, 3.25])  # door at x = 4, y = 1.5..2.5
    rir = model.rir(src, rcv, (0, 2)).astype(np.float64)
    onset = int(model.paths(src, rcv)[0].first_arrival * FS)
    early = rir[:, :, onset : onset + int(0.06 * FS)]
    ild = [ild_2_6k(e) for e in early]
    assert ild[0] > 1.0 and ild[1] == pytest.approx(-ild[0], abs=1e-6), ild
