"""Episode metrics with the SoundSpaces definitions.

SPL = S * d0 / max(d0, L), SoftSPL = max(0, 1 - d_T / d0) * d0 / max(d0, L) and
SNA = S * n* / max(n*, n), with d0 the geodesic start-goal distance, L the length walked, d_T
the geodesic distance left at the end, n* the fewest actions (STOP included) and n the actions
taken (every turn, forward step and the STOP).
"""

from __future__ import annotations


def spl(success: bool, geodesic_distance: float, path_length: float) -> float:
    if not success:
        return 0.0
    return geodesic_distance / max(geodesic_distance, path_length)


def soft_spl(distance_to_goal: float, geodesic_distance: float, path_length: float) -> float:
    progress = max(0.0, 1.0 - distance_to_goal / geodesic_distance)
    return progress * geodesic_distance / max(geodesic_distance, path_length)


def sna(success: bool, num_action: int, num_steps: int) -> float:
    if not success:
        return 0.0
    return num_action / max(num_action, num_steps)
