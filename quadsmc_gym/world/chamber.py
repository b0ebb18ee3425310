"""The test chamber of the paper (section 4.1): a closed acrylic box, 2.15 x 2.20 x 2.30 m.

World frame NED with the origin at the centre of the chamber floor: x north (the chamber's
2.15 m length), y east (2.20 m width), z down, so the floor is z = 0, the ceiling z = -2.30 and
an altitude of 1 m is z = -1. The hover point of every paper flight is (0, 0, -1).

This module is the one place these numbers live; the MJCF scene, the wind fields and the plots
read them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CHAMBER", "HOVER_POINT", "SURFACE_NORMALS", "Chamber"]


@dataclass(frozen=True)
class Chamber:
    """An axis-aligned closed box with its floor centre at the NED origin.

    Attributes:
        length_x: inside extent along world x (north), m (paper: 2.15).
        width_y: inside extent along world y (east), m (paper: 2.20).
        height: floor to ceiling, m (paper: 2.30).
    """

    length_x: float = 2.15
    width_y: float = 2.20
    height: float = 2.30

    def __post_init__(self) -> None:
        for k in ("length_x", "width_y", "height"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Chamber.{k} = {v!r} must be finite and > 0")

    @property
    def half_extents(self) -> np.ndarray:
        """(length_x / 2, width_y / 2), m, shape (2,)."""
        return np.array([self.length_x / 2.0, self.width_y / 2.0])

    @property
    def lower(self) -> np.ndarray:
        """Minimum corner (x, y, z) in NED, m: (-L/2, -W/2, -H) (z = -H is the ceiling)."""
        return np.array([-self.length_x / 2.0, -self.width_y / 2.0, -self.height])

    @property
    def upper(self) -> np.ndarray:
        """Maximum corner (x, y, z) in NED, m: (L/2, W/2, 0) (z = 0 is the floor)."""
        return np.array([self.length_x / 2.0, self.width_y / 2.0, 0.0])

    def altitude(self, pos: np.ndarray) -> np.ndarray:
        """Height above the floor, -z, m, (N,)."""
        return -np.asarray(pos, dtype=float)[..., 2]

    def side_wall_distance(self, pos: np.ndarray) -> np.ndarray:
        """Distance to the nearest of the four side walls, m, (N,); negative outside."""
        p = np.asarray(pos, dtype=float)
        h = self.half_extents
        return np.min(h - np.abs(p[..., :2]), axis=-1)

    def surface_distances(self, pos: np.ndarray) -> np.ndarray:
        """Signed distance to each of the six surfaces, m, (N, 6), positive inside.

        Columns: north wall (+x), south wall (-x), east wall (+y), west wall (-y), floor, ceiling.
        """
        p = np.asarray(pos, dtype=float)
        hx, hy = self.half_extents
        return np.stack([hx - p[..., 0], hx + p[..., 0], hy - p[..., 1], hy + p[..., 1],
                         -p[..., 2], self.height + p[..., 2]], axis=-1)

    def wall_distance(self, pos: np.ndarray) -> np.ndarray:
        """Distance to the nearest surface (walls, floor or ceiling), m, (N,); negative outside."""
        return np.min(self.surface_distances(pos), axis=-1)

    def contains(self, pos: np.ndarray) -> np.ndarray:
        """True where a position is inside the chamber (surfaces included), (N,) bool."""
        return self.wall_distance(pos) >= 0.0

    def require_inside(self, pos: np.ndarray, name: str = "pos") -> None:
        """Refuse start positions (M, 3) NED that are not strictly inside the side walls and
        below the ceiling (ValueError naming the first and the bounds). The floor is each
        caller's own test (a vehicle's landed height)."""
        p = np.asarray(pos, dtype=float).reshape(-1, 3)
        hx, hy = self.half_extents
        outside = ((np.abs(p[:, 0]) >= hx) | (np.abs(p[:, 1]) >= hy)
                   | (p[:, 2] <= -self.height) | ~np.isfinite(p).all(axis=1))
        if outside.any():
            k = int(np.argmax(outside))
            raise ValueError(f"{name}[{k}] = {p[k].tolist()} m is outside the chamber; allowed: "
                             f"|x| < {hx:g}, |y| < {hy:g}, -{self.height:g} < z (NED)")

    def outline_xy(self) -> np.ndarray:
        """The floor outline as a closed polygon (5, 2) of (x, y), m, for plots."""
        hx, hy = self.half_extents
        return np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy], [hx, hy]])


CHAMBER = Chamber()
"""The paper's chamber (section 4.1)."""

HOVER_POINT = (0.0, 0.0, -1.0)
"""The hover set-point of the paper's flights, NED, m: above the floor centre at 1 m."""

# Unit outward normals of the six surfaces, in the column order of Chamber.surface_distances.
SURFACE_NORMALS = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0],
                            [0, 0, 1.0], [0, 0, -1.0]])
SURFACE_NORMALS.setflags(write=False)
