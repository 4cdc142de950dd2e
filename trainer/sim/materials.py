"""Surface materials: colour for the RGB camera, absorption and transmission loss for hearing.

Absorption coefficients are typical published octave-band values (125 Hz - 8 kHz) for the
surface kind; the transmission loss is the one of a light interior partition (docs/SIMULATOR.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Octave band centres used by every frequency-dependent quantity of the acoustic model.
BANDS = np.array([125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0])

# Interior partition (plasterboard on studs), dB per octave band.
WALL_TRANSMISSION_LOSS_DB = np.array([17.0, 25.0, 33.0, 38.0, 42.0, 40.0, 42.0])

# Texture patterns the renderer knows (render.py).
FLAT, PLANKS, TILES, SPECKLE = 0, 1, 2, 3


@dataclass(frozen=True)
class Material:
    name: str
    colour: tuple[int, int, int]
    absorption: tuple[float, ...]  # one per band in BANDS
    pattern: int = FLAT


MATERIALS: tuple[Material, ...] = (
    Material("plaster", (214, 208, 196), (0.13, 0.10, 0.06, 0.05, 0.04, 0.04, 0.04), SPECKLE),
    Material("paint-blue", (150, 170, 196), (0.10, 0.08, 0.06, 0.05, 0.05, 0.05, 0.05), SPECKLE),
    Material("paint-green", (160, 190, 150), (0.10, 0.08, 0.06, 0.05, 0.05, 0.05, 0.05), SPECKLE),
    Material("wood-panel", (150, 104, 62), (0.28, 0.22, 0.17, 0.09, 0.10, 0.11, 0.11), PLANKS),
    Material("brick", (160, 82, 60), (0.03, 0.03, 0.03, 0.04, 0.05, 0.07, 0.07), TILES),
    Material("wood-floor", (168, 120, 74), (0.15, 0.11, 0.10, 0.07, 0.06, 0.07, 0.07), PLANKS),
    Material("carpet", (120, 96, 110), (0.08, 0.24, 0.57, 0.69, 0.71, 0.73, 0.73), SPECKLE),
    Material("tile", (200, 200, 205), (0.01, 0.01, 0.01, 0.02, 0.02, 0.02, 0.02), TILES),
    Material("concrete", (140, 140, 136), (0.01, 0.01, 0.02, 0.02, 0.02, 0.03, 0.03), SPECKLE),
    Material("ceiling-plaster", (236, 236, 232), (0.13, 0.10, 0.06, 0.05, 0.04, 0.04, 0.04)),
    Material("acoustic-tile", (228, 226, 220), (0.50, 0.70, 0.60, 0.70, 0.70, 0.50, 0.50), TILES),
    Material("fabric", (92, 110, 150), (0.35, 0.45, 0.57, 0.61, 0.59, 0.55, 0.55), SPECKLE),
    Material("leather", (90, 60, 40), (0.20, 0.25, 0.30, 0.30, 0.30, 0.30, 0.30)),
    Material("wood", (130, 90, 55), (0.10, 0.08, 0.07, 0.06, 0.06, 0.06, 0.06), PLANKS),
    Material("laminate-white", (225, 225, 220), (0.10, 0.08, 0.07, 0.06, 0.06, 0.06, 0.06)),
    Material("metal", (170, 175, 180), (0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05)),
    Material("books", (140, 60, 50), (0.30, 0.40, 0.45, 0.45, 0.50, 0.50, 0.50), PLANKS),
    Material("exterior", (80, 80, 80), (0.02, 0.02, 0.02, 0.03, 0.03, 0.04, 0.04)),
)

MATERIAL_INDEX: dict[str, int] = {m.name: i for i, m in enumerate(MATERIALS)}

WALL_MATERIALS = ("plaster", "paint-blue", "paint-green", "wood-panel", "brick", "concrete")
FLOOR_MATERIALS = ("wood-floor", "carpet", "tile", "concrete")
CEILING_MATERIALS = ("ceiling-plaster", "acoustic-tile")
FURNITURE_MATERIALS = ("fabric", "leather", "wood", "laminate-white", "metal", "books")


def absorption_table() -> np.ndarray:
    """Absorption coefficients, shape (num_materials, num_bands)."""
    return np.array([m.absorption for m in MATERIALS], dtype=np.float64)


def colour_table() -> np.ndarray:
    """Base colours in [0, 1], shape (num_materials, 3)."""
    return np.array([m.colour for m in MATERIALS], dtype=np.float64) / 255.0


def pattern_table() -> np.ndarray:
    return np.array([m.pattern for m in MATERIALS], dtype=np.int8)
