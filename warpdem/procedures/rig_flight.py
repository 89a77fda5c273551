"""The free-flight rigs' stage (``warpdem:stage:kind = "flight"``: the drop test, the throw test) and
its trackers, for the stage runner (:func:`warpdem.procedures.rig.run_rig` hands a rig whose one
stage is a flight to :func:`run_flight_rig`).

The stage places every ``fill = "lanes"`` factory (:func:`warpdem.usd.lanes.place_lanes`; the
pieces first, then the walls, in the description's order), starts the simulation and runs it free
for at most the stage's ``cap``, calling the measurement's tracker every ``sampleInterval`` of
simulated time (rounded to whole steps, at least one):

* ``rebound`` (:class:`ReboundTracker`): the highest point of each piece's centre of mass once it
  can have reached its plate (its free-fall time sqrt(2 h / g), h its ``dropHeight``): near the
  apex z(t) = z_max - g (t - t_max)^2 / 2, so a 0.2 ms sample misses it by at most 5e-8 m, against
  rises of 1-25 mm;
* ``touchdown`` (:class:`TouchdownTracker`): where and when each piece's lowest point first reaches
  the ground's top; with ``until = "touchdown"`` the run stops once every piece has (and the
  time-step check's TimeStepWarning, which sizes the step for impacts at the launch speed, is not
  raised: no impact is integrated).

The measurement then makes the records of :mod:`warpdem.procedures.rig_flight_measure`. The same
seed and fidelity give the same run bit for bit through the procedures (``run_drop_test``,
``run_throw_test``: the paper's materials) and through the rig as written (``warpdem simulate``,
a calibration test's ``scene``) (``tests/test_flight_rigs.py``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from warpdem.fidelity import piece_count
from warpdem.procedures.rig_load import COUNT_FIELDS

__all__ = [
    "FlightResult",
    "FlightState",
    "ReboundTracker",
    "TouchdownTracker",
    "run_flight",
    "run_flight_rig",
]


@dataclass
class FlightResult:
    """A free-flight rig's run as written (:func:`~warpdem.procedures.rig.run_scene`): its record
    (``result.json``'s content, with the measurement's responses) and where it was written."""

    record: dict
    run_dir: Path | None = None
    stages: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    picture: Path | None = None

    def to_dict(self) -> dict:
        return self.record


@dataclass
class FlightState:
    """What the flight stage leaves for the measurement."""

    placed: list
    """:class:`~warpdem.usd.lanes.LanePlacement` of each lanes factory, in order."""
    tracker: object | None
    """The measurement's tracker (None: the rig has no measurement)."""
    interval: int
    """Steps between two samples."""
    gravity: float
    """|g| [m/s^2] (the scene's; a flight rig's gravity points along -z)."""

    def column(self, name: str) -> np.ndarray:
        """An array of the placements (``position``, ``target`` ...) over every piece."""
        return np.concatenate([getattr(p, name) for p in self.placed])


class ReboundTracker:
    """The highest point of each piece's centre of mass once it can have reached its plate."""

    def __init__(self, release_z: np.ndarray, drop: np.ndarray, gravity: float):
        self.release_z = release_z
        self.drop = drop
        self.touch_z = release_z - drop  # the piece falls without turning
        self.t_touch = np.sqrt(2.0 * drop / gravity)
        self.apex = np.full(len(drop), -np.inf)
        self._all = float(np.max(self.t_touch))

    def sample(self, s) -> bool:
        if s.time >= self._all:
            np.maximum(self.apex, s.body_positions()[:, 2], out=self.apex)
        else:
            due = s.time >= self.t_touch
            if due.any():
                np.maximum(self.apex, s.body_positions()[:, 2], out=self.apex, where=due)
        return False

    def done(self) -> bool:
        return False

    def stage_info(self) -> dict:
        return {}


class TouchdownTracker:
    """Where (x) and when each piece's lowest point first reaches the ground's top ``top``."""

    def __init__(self, run, top: float):
        self.sb, self.r, self.top = run.sphere_body, run.radii, float(top)
        n = int(run.sim.model.body_count)
        lowest0 = np.full(n, np.inf)
        np.minimum.at(lowest0, self.sb, run.sim.sphere_positions()[:, 2] - self.r)
        self.drop = lowest0 - self.top  # the lowest point's height above the ground: the fall to touchdown
        self.x = np.full(n, np.nan)
        self.t = np.full(n, np.nan)

    def sample(self, s) -> bool:
        todo = np.isnan(self.x)
        if not todo.any():
            return True
        low = np.full(len(self.x), np.inf)
        np.minimum.at(low, self.sb, s.sphere_positions()[:, 2] - self.r)
        hit = todo & (low <= self.top)
        if hit.any():
            self.x[hit] = s.body_positions()[hit, 0]
            self.t[hit] = s.time
        return self.done()

    def done(self) -> bool:
        return bool(not np.isnan(self.x).any())

    def stage_info(self) -> dict:
        return {"landed": int(np.isfinite(self.x).sum())}


def _place(run, loaded) -> list:
    """Every lanes factory's pieces added to the scene (then the walls): their placements."""
    from warpdem.usd.factory import factory_count
    from warpdem.usd.lanes import place_lanes

    desc, names = loaded.description, loaded.materials
    density = {m.name: m.density for m in run.scene.materials}
    templates = run.scene.templates
    placed = []
    for f in desc.factories:
        mat = names.get(f.material, f.material)
        n = factory_count(f, desc.templates, density[mat])
        if f.fidelity_count != "none" and f.path not in loaded.user_counts:
            n = piece_count(run.preset, n, COUNT_FIELDS[f.fidelity_count])
        where = f"{loaded.path or 'the rig'}: {f.path}.warpdem:factory:count"
        _check_count(f, n, desc, where)
        p = place_lanes(f, templates, desc.walls, n, run.seed)
        _check_lanes_on_targets(f, p, desc, where)
        run.add_pieces(
            np.searchsorted(run.template_index, p.template), p.position, p.orientation, mat, p.velocity
        )
        placed.append(p)
    for w in desc.walls:
        run.scene.add_wall(replace(w, material=names.get(w.material, w.material)))
    return placed


def _check_count(f, n: int, desc, where: str) -> None:
    """Every target plate gets a piece (a plate with none has no rebound to average)."""
    from warpdem.errors import SceneError

    targets = f.lanes.targets
    if targets and n < len(targets):
        plates = [desc.wall_paths[k] for k in targets]
        raise SceneError(
            where,
            n,
            f"must be at least the {len(targets)} plates the factory targets ({plates}): each needs a piece",
        )


def _check_lanes_on_targets(f, placed, desc, where: str) -> None:
    """Every piece released over its plate: a lane beyond a box plate's extent across the lanes (y)
    would drop its piece past the plate (a rebound of about 0 in the mean)."""
    from warpdem.errors import SceneError

    for k in f.lanes.targets:
        w = desc.walls[k]
        half = getattr(w, "half_extents", None)
        if half is None or abs(abs(float(w.orientation[3])) - 1.0) > 1e-12:
            continue  # not an unrotated box: no extent to check against
        y = placed.position[placed.target == k, 1]
        lo, hi = float(w.position[1]) - float(half[1]), float(w.position[1]) + float(half[1])
        off = y[(y < lo) | (y > hi)]
        if off.size:
            raise SceneError(
                where,
                len(placed.position),
                f"{off.size} lane(s) fall beyond the plate {desc.wall_paths[k]} (y from {lo:.4g} to "
                f"{hi:.4g} m; a lane at y = {float(off[0]):.4g} m, laneSpacing {f.lanes.spacing:g} m): "
                "lower the count, narrow the lanes or lengthen the plate",
            )


def _tracker(run, desc, placed, g: float):
    m = desc.measurement
    if m is None:
        return None
    if m.instrument == "rebound":
        release_z = np.concatenate([p.position[:, 2] for p in placed])
        drop = np.concatenate([p.drop_height for p in placed])
        return ReboundTracker(release_z, drop, g)
    from warpdem.usd.lanes import target_top

    return TouchdownTracker(run, target_top(desc.walls[m.walls[0]]))


def run_flight(run, loaded, device: str = "cpu") -> FlightState:
    """The flight stage of ``loaded``'s rig on ``run`` (a :class:`~warpdem.procedures.run.ProcedureRun`
    whose scene its builder made, not yet started): place, start, run free with the measurement's
    tracker, record the stage and save the frames."""
    from warpdem.engine.builder import TimeStepWarning

    desc = loaded.description
    (stage,) = desc.stages
    placed = _place(run, loaded)
    g = -float(run.scene.gravity[2])
    with warnings.catch_warnings():
        if stage.until == "touchdown":
            # the time-step check sizes the step for impacts at the launch speed; this stage stops
            # at touchdown, so no impact is ever integrated
            warnings.simplefilter("ignore", TimeStepWarning)
        sim = run.start(device)
    tracker = _tracker(run, desc, placed, g)
    interval = max(1, int(round(stage.sample_interval / sim.dt)))
    until_touchdown = stage.until == "touchdown"

    def sample(s, diag) -> bool:
        if tracker is None:
            return False
        stop = tracker.sample(s)
        return bool(stop and until_touchdown)

    sim.run(stage.cap, callback=sample, interval=interval)
    run.frames.record()
    run.end_stage(stage.name, None, **(tracker.stage_info() if tracker is not None else {}))
    run.save_frames()
    return FlightState(placed, tracker, interval, g)


def run_flight_rig(run, loaded, device: str, *, strict: bool = True) -> FlightResult:
    """Run ``loaded``'s flight stage on ``run``, measure, write the run folder (``result.json``, the
    measurement's picture, ``frames.npz``) and return the :class:`FlightResult`. ``strict``: a run
    the measurement cannot use (no piece reached its plate, none landed) raises; otherwise it is
    recorded (``measurement_error``) with the responses NaN."""
    from warpdem.procedures.rig_flight_measure import measure_flight

    with run:
        state = run_flight(run, loaded, device)
    return measure_flight(run, loaded, state, strict=strict)
