"""Kinematic wall motion from USD, as :class:`warpdem.scene.Motion` (piecewise linear).

Two encodings (warp-usd-style.md §2.4), looked up on the collider and on each of its ancestors:

1. **Time-sampled xformOps** (translate, rotateX/Y/Z, rotateXYZ..., orient) of a prim: its local
   transform is evaluated the way USD interpolates it (op values linearly, orient by slerp) at
   the authored time codes, plus extra points so that no step turns more than 60 degrees (a
   ``rotateZ`` from 0 to 720 degrees in one segment is two turns, not none). The translation of
   the prim's origin and the angle about one fixed world axis become keyframes; the rate of each
   segment is the exact derivative of the interpolation, so position and velocity agree.
   Rotations about more than one axis, and origins that move on curves (a pivot away from the
   prim's origin), are rejected: the engine rotates a wall about its own origin.
2. **Constant rates** on a kinematic rigid body (``PhysicsRigidBodyAPI`` with
   ``physics:kinematicEnabled = 1``): ``physics:velocity`` [m/s] and ``physics:angularVelocity``
   [deg/s] in the parent's frame, rotation about the prim's origin, between
   ``warpdem:motion:startTime`` and ``warpdem:motion:stopTime``. Time samples win over rates.

Nested movers add up (a machine travelling at 8 km/h carrying an auger that spins at 1000 r/min):
any number may translate, one may rotate, and nothing below the rotating prim may translate.
``warpdem:motion:trigger = "rest"`` makes all times count from the moment the fill is at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdPhysics

from warpdem.scene import Motion, Segments
from warpdem.usd.stage import StageReader

__all__ = ["wall_motion", "shift_motion", "region_motion"]

_ROTATE_OPS = {
    UsdGeom.XformOp.TypeRotateX,
    UsdGeom.XformOp.TypeRotateY,
    UsdGeom.XformOp.TypeRotateZ,
    UsdGeom.XformOp.TypeRotateXYZ,
    UsdGeom.XformOp.TypeRotateXZY,
    UsdGeom.XformOp.TypeRotateYXZ,
    UsdGeom.XformOp.TypeRotateYZX,
    UsdGeom.XformOp.TypeRotateZXY,
    UsdGeom.XformOp.TypeRotateZYX,
}
_MAX_STEP_DEG = 60.0
_POS_TOL = 1e-7  # [m] an origin farther than this from its keyframe line moves on a curve
_AXIS_TOL = 1e-6


@dataclass
class _Mover:
    prim: Usd.Prim
    translation: Segments | None
    angle: Segments | None
    axis: np.ndarray
    pivot: np.ndarray
    trigger: str


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _conj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _dir(m: Gf.Matrix4d, v) -> np.ndarray:
    return np.array(m.TransformDir(Gf.Vec3d(*map(float, v))), dtype=np.float64)


def _parent_world(rd: StageReader, prim) -> Gf.Matrix4d:
    parent = prim.GetParent()
    if not parent or parent.IsPseudoRoot() or not UsdGeom.Xformable(parent):
        return Gf.Matrix4d(1.0)
    return rd.world(parent, 0.0)


def _sampled(rd: StageReader, prim, xf, ops, trigger: str) -> _Mover | None:
    tcs = sorted({float(t) for op in ops for t in op.GetTimeSamples()})
    if len(tcs) < 2:
        return None
    dense = []
    for a, b in zip(tcs[:-1], tcs[1:]):
        n = 1
        for op in ops:
            if op.GetOpType() in _ROTATE_OPS and op.GetNumTimeSamples() > 1:
                d = np.abs(np.atleast_1d(op.Get(Usd.TimeCode(b))) - np.atleast_1d(op.Get(Usd.TimeCode(a))))
                n = max(n, math.ceil(float(d.max()) / _MAX_STEP_DEG))
        dense.extend(a + (b - a) * k / n for k in range(n))
    dense.append(tcs[-1])
    parent = _parent_world(rd, prim)

    def pose(tc):
        p, q, _ = rd.decompose(prim, xf.GetLocalTransformation(Usd.TimeCode(tc)) * parent)
        return p, q

    p0, q0 = pose(rd.tc0)
    pos = np.zeros((len(dense), 3))
    ang = np.zeros(len(dense))
    axis = None
    prev_q = None
    for k, tc in enumerate(dense):
        p, q = pose(tc)
        pos[k] = p - p0
        if prev_q is None:
            rel = _qmul(q, _conj(q0))
            prev_q = q0
        else:
            rel = _qmul(q, _conj(prev_q))
        if rel[3] < 0:
            rel = -rel
        s = float(np.linalg.norm(rel[:3]))
        step = 2.0 * math.atan2(s, rel[3])
        if step > 1e-12:
            a = rel[:3] / s
            if axis is None:
                axis = a
            elif np.linalg.norm(np.cross(a, axis)) > _AXIS_TOL:
                raise rd.fail(
                    prim,
                    "xformOpOrder",
                    [str(o.GetOpName()) for o in ops],
                    f"the time-sampled rotation turns about more than one axis ({axis.round(6).tolist()} and "
                    f"{a.round(6).tolist()}); warpdem walls rotate about one fixed axis",
                )
            step *= float(np.sign(np.dot(a, axis)))
        ang[k] = (ang[k - 1] if k else 0.0) + step
        prev_q = q
    # keyframes at the authored time codes; dense points must lie on their lines
    key = [dense.index(tc) for tc in tcs]
    t_key = np.array([rd.time(tc) for tc in tcs])
    t_dense = np.array([rd.time(tc) for tc in dense])
    line = np.stack([np.interp(t_dense, t_key, pos[key, i]) for i in range(3)], axis=1)
    if float(np.max(np.linalg.norm(line - pos, axis=1))) > _POS_TOL + 1e-6 * float(np.abs(pos).max()):
        raise rd.fail(
            prim,
            "xformOpOrder",
            [str(o.GetOpName()) for o in ops],
            "the prim's origin moves on a curve (a rotation about a pivot away from its origin, or a "
            "translation inside a rotation); put the pivot at the origin: translate first, then rotate",
        )
    # float32 op values interpolate with ~1e-7 relative rounding
    if float(np.max(np.abs(np.interp(t_dense, t_key, ang[key]) - ang))) > 1e-6 * max(
        1.0, float(np.abs(ang).max())
    ):
        raise rd.fail(prim, "xformOpOrder", [str(o.GetOpName()) for o in ops], "the angle must vary linearly")
    trans = Segments.keyframes(t_key, pos[key]) if np.any(np.abs(pos[key]) > 1e-12) else None
    angle = Segments.keyframes(t_key, ang[key]) if axis is not None else None
    return _Mover(prim, trans, angle, axis if axis is not None else np.array([0.0, 0.0, 1.0]), p0, trigger)


def _constant(rd: StageReader, prim, trigger: str) -> _Mover | None:
    if not prim.HasAPI(UsdPhysics.RigidBodyAPI) or not rd.get(prim, "physics:kinematicEnabled"):
        return None
    v = rd.vector(prim, "physics:velocity")
    w = rd.vector(prim, "physics:angularVelocity")
    if not np.any(v) and not np.any(w):
        return None
    start = rd.number(prim, "warpdem:motion:startTime", unit="s")
    stop = rd.get(prim, "warpdem:motion:stopTime")
    if not stop > start:
        raise rd.fail(
            prim, "warpdem:motion:stopTime", stop, f"must be > warpdem:motion:startTime = {start:g} s"
        )
    parent = _parent_world(rd, prim)
    v_w = _dir(parent, v)
    w_w = np.radians(_dir(parent, w))  # physics:angularVelocity is in degrees per second
    speed = float(np.linalg.norm(w_w))
    pivot, _, _ = rd.decompose(prim, rd.world(prim, 0.0))
    return _Mover(
        prim,
        Segments.constant_rate(v_w, start, stop) if np.any(v_w) else None,
        Segments.constant_rate(speed, start, stop, dim=1) if speed > 0 else None,
        w_w / speed if speed > 0 else np.array([0.0, 0.0, 1.0]),
        pivot,
        trigger,
    )


def _mover(rd: StageReader, prim) -> _Mover | None:
    xf = UsdGeom.Xformable(prim)
    if not xf:
        return None
    trigger = str(rd.get(prim, "warpdem:motion:trigger"))
    if trigger not in ("time", "rest"):
        raise rd.fail(prim, "warpdem:motion:trigger", trigger, 'must be "time" or "rest"')
    ops = xf.GetOrderedXformOps()
    if any(op.GetNumTimeSamples() > 1 for op in ops):
        return _sampled(rd, prim, xf, ops, trigger)
    return _constant(rd, prim, trigger)


def _sum(segs: list[Segments]) -> Segments | None:
    if not segs:
        return None
    if len(segs) == 1:
        return segs[0]
    t = np.unique(np.concatenate([s.times for s in segs]))
    values = np.array([sum(s(x) for s in segs) for x in t])
    rates = np.array([sum(s.rate(x) for s in segs) for x in t])
    return Segments(t, values, rates)


def wall_motion(rd: StageReader, prim, origin: np.ndarray) -> tuple[Motion, str]:
    """The motion of collider ``prim`` whose wall origin is at ``origin`` [m] (world, t = 0), and
    its trigger ("time" or "rest")."""
    chain = []
    p = prim
    while p and not p.IsPseudoRoot():
        chain.append(p)
        p = p.GetParent()
    chain.reverse()
    movers = [m for m in (_mover(rd, q) for q in chain) if m is not None]
    if not movers:
        return Motion.still(), "time"
    triggers = sorted({m.trigger for m in movers})
    if len(triggers) > 1:
        raise rd.fail(
            prim,
            "warpdem:motion:trigger",
            triggers,
            "the moving prims above this collider must share one trigger",
        )
    rotating = [m for m in movers if m.angle is not None]
    if len(rotating) > 1:
        raise rd.fail(
            prim,
            "xformOp",
            [str(m.prim.GetPath()) for m in rotating],
            "only one prim above a collider may rotate",
        )
    angle, axis = None, (0.0, 0.0, 1.0)
    if rotating:
        r = rotating[0]
        level = chain.index(r.prim)
        inner = [m for m in movers if m.translation is not None and chain.index(m.prim) > level]
        if inner:
            raise rd.fail(
                inner[0].prim,
                "xformOp",
                "<translation>",
                f"must not translate inside the rotating {r.prim.GetPath()}",
            )
        off = np.asarray(origin, dtype=np.float64) - r.pivot
        if float(np.linalg.norm(np.cross(off, r.axis))) > 1e-9 * max(1.0, float(np.linalg.norm(off))):
            raise rd.fail(
                prim,
                "xformOp",
                f"<origin {np.round(origin, 6).tolist()}>",
                f"must lie on the rotation axis {np.round(r.axis, 6).tolist()} through {r.prim.GetPath()}'s "
                f"origin {np.round(r.pivot, 6).tolist()}: the engine rotates a wall about its own origin",
            )
        angle, axis = r.angle, tuple(float(x) for x in r.axis)
    translation = _sum([m.translation for m in movers if m.translation is not None])
    return Motion(translation=translation, angle=angle, axis=axis), triggers[0]


def region_motion(rd: StageReader, prim) -> tuple[Segments | None, str, str]:
    """How a factory region moves with the prims above it (and itself): (the summed translation of
    its origin [m] as Segments, or None; the path of a prim that rotates it, or ""; the trigger).
    Unlike :func:`wall_motion` this does not refuse a rotation: a factory region is not a wall, and
    only a timed release needs to know where the region is later (the caller refuses a rotating
    region there)."""
    chain = []
    p = prim
    while p and not p.IsPseudoRoot():
        chain.append(p)
        p = p.GetParent()
    movers = [m for m in (_mover(rd, q) for q in reversed(chain)) if m is not None]
    if not movers:
        return None, "", "time"
    rotating = next((str(m.prim.GetPath()) for m in movers if m.angle is not None), "")
    triggers = sorted({m.trigger for m in movers})
    trigger = triggers[0] if len(triggers) == 1 else "mixed"
    return _sum([m.translation for m in movers if m.translation is not None]), rotating, trigger


def shift_motion(motion: Motion, dt: float) -> Motion:
    """The same motion started ``dt`` seconds later."""

    def shift(s):
        return None if s is None else Segments(s.times + dt, s.values, s.rates)

    return Motion(translation=shift(motion.translation), angle=shift(motion.angle), axis=motion.axis)
