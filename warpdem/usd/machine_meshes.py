"""Triangle and quad meshes of the simplified throwing machine (plain NumPy, no USD): the auger's
helical flight, the trough, the housing, a paddle and the hood. Each returns (points (N, 3),
face vertex counts, face vertex indices) in metres, for :mod:`warpdem.usd.assets` to author.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["auger_flight_mesh", "trough_mesh", "housing_mesh", "paddle_mesh", "hood_mesh"]


def auger_flight_mesh(
    outer_radius: float,
    inner_radius: float,
    pitch: float,
    length: float,
    thickness: float,
    segments_per_turn: int = 48,
):
    """A closed (watertight) single-start helical flight about +y, from y = 0 to ``length``: a
    rectangle (radial ``inner_radius``..``outer_radius``, axial ``thickness``) swept along the
    helix y = pitch * phi / (2 pi), x = r cos(phi), z = r sin(phi). Turning it positively about +y
    conveys towards +y. Returns (points (N, 3), faceVertexCounts (F,), faceVertexIndices)."""
    turns = length / pitch
    n = max(2, int(math.ceil(turns * segments_per_turn)) + 1)
    phi = np.linspace(0.0, 2 * math.pi * turns, n)
    y = pitch * phi / (2 * math.pi)
    h = 0.5 * thickness
    # clip the swept rectangle to 0 <= y <= length at the ends
    y = np.clip(y, h, length - h)
    corners = [(inner_radius, -h), (outer_radius, -h), (outer_radius, h), (inner_radius, h)]
    pts = np.zeros((n, 4, 3))
    for c, (r, dy) in enumerate(corners):
        pts[:, c] = np.stack([r * np.cos(phi), y + dy, r * np.sin(phi)], axis=1)
    quads = []
    for k in range(n - 1):
        a, b = 4 * k, 4 * (k + 1)
        for c in range(4):
            d = (c + 1) % 4
            quads.append((a + c, a + d, b + d, b + c))
    quads.append((3, 2, 1, 0))  # start cap
    e = 4 * (n - 1)
    quads.append((e, e + 1, e + 2, e + 3))  # end cap
    idx = np.asarray(quads, dtype=np.int32)
    return pts.reshape(-1, 3), np.full(len(idx), 4, dtype=np.int32), idx.ravel()


def trough_mesh(
    radius: float,
    side_height: float,
    length: float,
    window_start: float,
    window_arc_deg: float = 90.0,
    arc_segments: int = 24,
    station_step: float = 0.05,
):
    """An open U-trough along +y (a single sheet, normals inwards): a half cylinder of ``radius``
    below the axis (z = 0) and vertical sides up to z = ``side_height``, from y = 0 to ``length``.
    The outlet window: faces with y > ``window_start`` on the rear-lower arc (from -x down through
    ``window_arc_deg``) are left out. Returns (points, faceVertexCounts, faceVertexIndices)."""
    phi = np.linspace(math.pi, 2 * math.pi, arc_segments + 1)
    profile = [(-radius, side_height, None)]
    profile += [(radius * math.cos(p), radius * math.sin(p), p) for p in phi]
    profile += [(radius, side_height, None)]
    ny = max(2, int(math.ceil(length / station_step)) + 1)
    ys = np.linspace(0.0, length, ny)
    if window_start not in ys:
        ys = np.unique(np.append(ys, window_start))
    m = len(profile)
    pts = np.array([(x, y, z) for y in ys for (x, z, _) in profile], dtype=np.float64)
    lo, hi = math.pi, math.pi + math.radians(window_arc_deg)
    quads = []
    for j in range(len(ys) - 1):
        for i in range(m - 1):
            p0, p1 = profile[i][2], profile[i + 1][2]
            in_arc = p0 is not None and p1 is not None and lo - 1e-9 <= p0 and p1 <= hi + 1e-9
            if in_arc and ys[j] >= window_start - 1e-12:
                continue
            a, b = j * m + i, (j + 1) * m + i
            quads.append((a, b, b + 1, a + 1))
    idx = np.asarray(quads, dtype=np.int32)
    return pts, np.full(len(idx), 4, dtype=np.int32), idx.ravel()


def housing_mesh(
    radius: float,
    length: float,
    cutouts=(),
    arc_segments: int = 48,
    station_step: float = 0.05,
):
    """A tube sheet of ``radius`` around +y (the auger housing), from y = 0 to ``length``, with
    ``cutouts``: (y0, y1, phi0_deg, phi1_deg) windows whose faces are left out, the angle phi
    measured in the x-z plane from +x towards +z (x = r cos phi, z = r sin phi). Cut boundaries
    must fall on the ``arc_segments`` grid (360 / arc_segments deg) and are added as stations
    along y. Returns (points, faceVertexCounts, faceVertexIndices)."""
    step = 360.0 / arc_segments
    for c in cutouts:
        for a in c[2:]:
            if abs(a / step - round(a / step)) > 1e-9:
                raise ValueError(f"cutout angle {a} deg is not on the {step:g} deg grid")
    ny = max(2, int(math.ceil(length / station_step)) + 1)
    ys = np.unique(np.concatenate([np.linspace(0.0, length, ny), [c[i] for c in cutouts for i in (0, 1)]]))
    ys = ys[(ys >= 0) & (ys <= length)]
    phi = np.radians(step * np.arange(arc_segments))
    pts = np.array([(radius * math.cos(p), y, radius * math.sin(p)) for y in ys for p in phi])
    quads = []
    for j in range(len(ys) - 1):
        yc = 0.5 * (ys[j] + ys[j + 1])
        for k in range(arc_segments):
            ac = step * (k + 0.5)
            if any(c[0] <= yc <= c[1] and c[2] <= ac <= c[3] for c in cutouts):
                continue
            a, b = j * arc_segments + k, j * arc_segments + (k + 1) % arc_segments
            quads.append((a, a + arc_segments, b + arc_segments, b))
    idx = np.asarray(quads, dtype=np.int32)
    return pts, np.full(len(idx), 4, dtype=np.int32), idx.ravel()


def paddle_mesh(
    inner_radius: float, outer_radius: float, y0: float, y1: float, thickness: float, count: int = 4
):
    """``count`` flat radial paddles (thrower blades) about +y, evenly spaced in angle, each a closed
    box: radial ``inner_radius``..``outer_radius``, axial ``y0``..``y1``, ``thickness`` across
    (tangentially), the first at phi = 0 (+x; phi from +x towards +z). Returns (points,
    faceVertexCounts, faceVertexIndices)."""
    pts, quads = [], []
    h = 0.5 * thickness
    for k in range(count):
        phi = 2 * math.pi * k / count
        er = np.array([math.cos(phi), 0.0, math.sin(phi)])
        et = np.array([-math.sin(phi), 0.0, math.cos(phi)])
        ey = np.array([0.0, 1.0, 0.0])
        base = len(pts)
        for r in (inner_radius, outer_radius):
            for y in (y0, y1):
                for d in (-h, h):
                    pts.append(r * er + y * ey + d * et)
        # corner index: 4 * (r is outer) + 2 * (y is y1) + (d is +h); faces wound outwards
        for f in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)):
            quads.append(tuple(base + i for i in f))
    idx = np.asarray(quads, dtype=np.int32)
    return np.asarray(pts), np.full(len(idx), 4, dtype=np.int32), idx.ravel()

def hood_mesh(y0: float, z0: float, radius: float, arc_deg: float, x0: float, x1: float, segments: int = 16):
    """A curved sheet (a sector of a cylinder whose axis runs along x, from ``x0`` to ``x1``): points
    (x, y0 + radius (1 - cos a), z0 + radius sin a) for a in 0..``arc_deg``. At a = 0 it is vertical
    (at y = y0, z = z0); a stream rising along it on its +y side is turned by ``arc_deg`` towards +y
    (at 90 deg it leaves along +y). Returns (points, faceVertexCounts, faceVertexIndices)."""
    a = np.radians(np.linspace(0.0, arc_deg, segments + 1))
    pts = np.array(
        [(x, y0 + radius * (1 - math.cos(t)), z0 + radius * math.sin(t)) for t in a for x in (x0, x1)]
    )
    quads = [(2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2) for i in range(segments)]
    idx = np.asarray(quads, dtype=np.int32)
    return pts, np.full(len(idx), 4, dtype=np.int32), idx.ravel()
