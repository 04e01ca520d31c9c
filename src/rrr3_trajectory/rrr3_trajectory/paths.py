"""Polygonal paths of the platform centre C with a constant orientation phi (paper Section VI).

The paper traces a triangle and a rectangle but gives no vertices; the defaults below sit around the
centroid of the base triangle O1 O2 O3 (eq. 7), where both singularity measures of the paper's robot
stay above 0.45 in the default working mode (see the package README for the numbers).

The constructors check the geometry, which no parameter range can express (PathError naming the
argument or vertex); phi and the scalar arguments are checked where they enter (trajectory_params for
the node, rrr3_model.checks in the helpers below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from rrr3_model import checks

# Centroid of the paper's base joints O1=(0,0), O2=(1,0), O3=(1/2, sqrt(3)/2) (eq. 7).
BASE_CENTROID: tuple[float, float] = (0.5, math.sqrt(3.0) / 6.0)
DEFAULT_TRIANGLE_SIDE = 0.25  # m, equilateral, horizontal base edge
DEFAULT_RECTANGLE_SIZE: tuple[float, float] = (0.25, 0.15)  # m, (width along x, height along y)

MIN_EDGE = 1e-6  # m: shorter edges are degenerate (a repeated vertex)
_RIGHT_ANGLE_TOL = 1e-6  # |cos| of a rectangle's corner angle accepted as 90 degrees


class PathError(ValueError):
    """A path definition is invalid (the message names the offending argument or vertex)."""


@dataclass(frozen=True, eq=False)
class Polygon:
    """Vertices (n, 2) in m visited in order with phi (rad) held constant; `closed` adds the edge back to vertex 1.

    The array is validated and stored read-only: finite, n >= 3, no edge shorter than MIN_EDGE,
    and not all vertices on one line. phi is a finite float. Equality is identity (arrays have no
    single truth value).
    """

    vertices: np.ndarray
    phi: float = 0.0
    closed: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _check_vertices(self.vertices, self.closed))

    @cached_property
    def waypoints(self) -> np.ndarray:
        """The points visited in order, (n_edges + 1, 2): the vertices, then vertex 1 again when closed."""
        return _read_only(np.vstack((self.vertices, self.vertices[:1])) if self.closed else self.vertices)

    @property
    def n_edges(self) -> int:
        return len(self.waypoints) - 1

    @cached_property
    def edge_vectors(self) -> np.ndarray:
        """P_{k+1} - P_k for each edge, (n_edges, 2)."""
        return _read_only(np.diff(self.waypoints, axis=0))

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        return _read_only(np.hypot(self.edge_vectors[:, 0], self.edge_vectors[:, 1]))

    @property
    def perimeter(self) -> float:
        """Total length of the traced edges (of the open polyline when not closed), m."""
        return float(np.sum(self.edge_lengths))

    def poses(self, points: np.ndarray) -> np.ndarray:
        """Platform poses (..., 3) = (x, y, phi) for points (..., 2) on this path."""
        return np.concatenate((points, np.full((*points.shape[:-1], 1), self.phi)), axis=-1)

    def sample(self, step: float) -> tuple[np.ndarray, np.ndarray]:
        """Poses (k, 3) along the whole path, no two consecutive ones farther apart than `step` (m).

        Every vertex is included. Also returns the arc length (k,) of each pose from the start.
        """
        step = checks.number("'step'", step, above=0.0, error=PathError)
        pts, arcs = [], []
        start = 0.0
        for p0, e, length in zip(self.waypoints[:-1], self.edge_vectors, self.edge_lengths, strict=True):
            u = np.arange(math.ceil(length / step)) / math.ceil(length / step)
            pts.append(p0 + u[:, None] * e)
            arcs.append(start + u * length)
            start += length
        pts.append(self.waypoints[-1:])
        arcs.append(np.array([start]))
        return self.poses(np.vstack(pts)), np.concatenate(arcs)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _check_vertices(vertices: Any, closed: bool) -> np.ndarray:
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError):
        raise PathError(f"'vertices' must be an (n, 2) array of numbers, got {vertices!r}") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise PathError(f"'vertices' must have shape (n, 2), got {v.shape}")
    if len(v) < 3:
        raise PathError(f"a polygon needs at least 3 vertices, got {len(v)}")
    bad = np.argwhere(~np.isfinite(v))
    if bad.size:
        raise PathError(f"vertex {bad[0][0] + 1} is not finite: {v[bad[0][0]].tolist()}")
    n = len(v)
    ends = range(n) if closed else range(n - 1)
    for k in ends:
        if math.dist(v[k], v[(k + 1) % n]) < MIN_EDGE:
            raise PathError(
                f"edge from vertex {k + 1} to vertex {(k + 1) % n + 1} is shorter than {MIN_EDGE} m "
                f"(repeated vertex {v[k].tolist()}; a closed polygon returns to vertex 1 by itself)"
            )
    # The second singular value of the centred vertices is their spread across the best-fit line.
    if np.linalg.svd(v - v.mean(axis=0), compute_uv=False)[1] < MIN_EDGE:
        raise PathError(f"the vertices are collinear, so they enclose nothing: {v.tolist()}")
    return _read_only(v)


def _point(name: str, value: Any) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        p = np.full(0, np.nan)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise PathError(f"'{name}' must be two finite numbers (x, y) in m, got {value!r}")
    return p


def default_triangle_vertices(centre: Any = BASE_CENTROID, side: float = DEFAULT_TRIANGLE_SIDE) -> np.ndarray:
    """Equilateral triangle with centroid `centre`, horizontal base, counter-clockwise from the lower-left vertex."""
    c = _point("centre", centre)
    side = checks.number("'side'", side, above=0.0, error=PathError)
    h = side / (2.0 * math.sqrt(3.0))  # inradius: centroid to base edge
    return c + np.array([[-side / 2.0, -h], [side / 2.0, -h], [0.0, 2.0 * h]])


def rectangle_vertices(corner: Any, size: Any) -> np.ndarray:
    """Axis-aligned rectangle, counter-clockwise from its lower-left `corner`; size = (width, height) in m."""
    c = _point("corner", corner)
    wh = _point("size", size)
    if np.any(wh <= 0.0):
        raise PathError(f"'size' must be positive (width, height), got {wh.tolist()}")
    w, h = wh
    return c + np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])


def triangle(vertices: Any = None, phi: float = 0.0) -> Polygon:
    """A closed triangle; `None` gives the default equilateral one (side 0.25 m around BASE_CENTROID)."""
    poly = Polygon(default_triangle_vertices() if vertices is None else vertices, phi)
    if len(poly.vertices) != 3:
        raise PathError(f"a triangle needs 3 vertices, got {len(poly.vertices)}")
    return poly


def rectangle(
    centre: Any = None,
    size: Any = None,
    *,
    corner: Any = None,
    vertices: Any = None,
    phi: float = 0.0,
) -> Polygon:
    """A closed rectangle, by `centre` or lower-left `corner` plus `size` (axis-aligned), or by 4 `vertices`.

    With nothing given: 0.25 m x 0.15 m around BASE_CENTROID. Explicit vertices may be rotated but
    every corner must be a right angle.
    """
    if vertices is not None:
        if centre is not None or size is not None or corner is not None:
            raise PathError("give either 'vertices' or 'centre'/'corner' with 'size', not both")
        return _checked_rectangle(Polygon(vertices, phi))
    if centre is not None and corner is not None:
        raise PathError("give either 'centre' or 'corner', not both")
    wh = _point("size", DEFAULT_RECTANGLE_SIZE if size is None else size)
    if corner is None:
        corner = _point("centre", BASE_CENTROID if centre is None else centre) - wh / 2.0
    return Polygon(rectangle_vertices(corner, wh), phi)


def _checked_rectangle(poly: Polygon) -> Polygon:
    if len(poly.vertices) != 4:
        raise PathError(f"a rectangle needs 4 vertices, got {len(poly.vertices)}")
    e = poly.edge_vectors
    nxt = np.roll(e, -1, axis=0)
    cos = np.abs(np.sum(e * nxt, axis=1)) / (poly.edge_lengths * np.roll(poly.edge_lengths, -1))
    bad = np.flatnonzero(cos > _RIGHT_ANGLE_TOL)
    if bad.size:
        k = int(bad[0])
        angle = math.degrees(math.acos(min(1.0, float(cos[k]))))
        raise PathError(f"not a rectangle: the corner at vertex {(k + 1) % 4 + 1} is {90.0 - angle:.6g} deg off 90")
    return poly
