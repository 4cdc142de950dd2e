"""The listener's head: Woodworth interaural time difference and a spherical head shadow.

A rigid sphere of radius 8.75 cm with ears at +-90 degrees. Angles are measured in the head
frame: the lateral angle is the angle of the arrival direction out of the median plane
(positive to the left), so front/back and up/down sources with the same lateral angle get the
same cues, as on a real spherical head.
"""

from __future__ import annotations

import numpy as np

SPEED_OF_SOUND = 343.0  # m/s
HEAD_RADIUS = 0.0875  # m
EAR_DISTANCE = 0.18  # m, for the interaural coherence of the diffuse field
ALPHA_MIN = 0.1
# Brown & Duda place the deepest shadow at 150 deg, which adds a "bright spot" behind the head
# and makes the high-frequency ILD peak near 60 deg of azimuth and then fall. We put it at 180
# deg so the ILD grows monotonically with lateral angle (docs/SIMULATOR.md, Physics targets).
THETA_MIN = np.pi


def woodworth_itd(lateral: np.ndarray) -> np.ndarray:
    """Interaural time difference (s), positive when the left ear leads.

    Woodworth's far-field formula (a / c) (theta + sin theta) for lateral angle theta:
    261 / 488 / 656 us at 30 / 60 / 90 deg.
    """
    lateral = np.asarray(lateral, dtype=np.float64)
    return HEAD_RADIUS / SPEED_OF_SOUND * (lateral + np.sin(lateral))


def head_shadow(freqs: np.ndarray, ear_angle: np.ndarray) -> np.ndarray:
    """Brown-Duda one-pole/one-zero head-shadow filter, complex response (..., F).

    ``ear_angle``: angle between the arrival direction and the ear's axis (0 = straight into the
    ear, pi = from the far side). The response is 1 at DC and tends to alpha(angle) at high
    frequency: +6 dB facing the ear, -20 dB in the deepest shadow.
    """
    angle = np.asarray(ear_angle, dtype=np.float64)[..., None]
    alpha = (1 + ALPHA_MIN / 2) + (1 - ALPHA_MIN / 2) * np.cos(angle / THETA_MIN * np.pi)
    w = 2 * np.pi * np.asarray(freqs, dtype=np.float64) / (2 * SPEED_OF_SOUND / HEAD_RADIUS)
    return (1 + 1j * alpha * w) / (1 + 1j * w)


def head_frame(heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left) unit vectors in plan coordinates for a rotation about the up axis."""
    forward = np.array([-np.sin(heading_rad), np.cos(heading_rad), 0.0])
    left = np.array([-np.cos(heading_rad), -np.sin(heading_rad), 0.0])
    return forward, left


def interaural_coherence(freqs: np.ndarray) -> np.ndarray:
    """Coherence of a diffuse field between two points 18 cm apart: sinc(k d)."""
    kd = 2 * np.pi * np.asarray(freqs, dtype=np.float64) * EAR_DISTANCE / SPEED_OF_SOUND
    return np.sinc(kd / np.pi)
