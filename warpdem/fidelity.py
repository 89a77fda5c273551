"""Fidelity presets of the test procedures (read by the procedures and by :mod:`warpdem.usd.fidelity`,
which applies them to a USD scene): ``smoke`` (seconds: tests), ``quick`` (the default) and
``paper`` (the paper's piece count, modulus and replicates).

A preset may lower the stalk's shear modulus (standard DEM practice: the Rayleigh time step grows as
1/sqrt(G), so a 69x softer stalk runs 8.3x fewer steps), the number of pieces and the number of
replicates. It never changes the geometry of the rigs, the piece templates, the lift speed or the
contact model. :meth:`Fidelity.describe` lists what differs from the paper; every run prints it
(through its ``progress`` callback) and records it in its ``result.json``.

**The rig's stopping rules.** The caps of the settling stages, the rest criterion, the frame
interval and the silhouettes' pixel size belong to the rig (its USD asset: the stages'
``warpdem:stage:cap``, the PhysicsScene's ``warpdem:procedure:*``, the measurement's
``warpdem:measure:pixelSize``). A preset field left ``None`` keeps the rig's value; a value replaces
it, with one meaning for every rig (:func:`stage_cap`: ``fill_cap`` caps the fill stages,
``swap_cap`` the swap and trim stages, ``final_cap`` the final stage). ``smoke`` shortens the caps;
``quick`` and ``paper`` keep the rig's (the packaged rigs': fill 3 s, swap/trim 1 s, final 3 s).
:meth:`Fidelity.resolved` fills the ``None`` fields from a rig, and is what a run records.
**Pieces** (:func:`piece_count`): a preset's count that differs from the paper's 500 replaces the
count of a rig's fill; the paper's 500 (``quick``, ``paper``) keeps the rig's.

=======  ========  ======================  =======  ====
preset   stalk G   pieces (cyl. / plate)   dt       reps
=======  ========  ======================  =======  ====
smoke    3e6 Pa    200 / 500               83 us    1
quick    1e7 Pa    500 / 500               36.4 us  1
paper    0.69 GPa  500 / 500               4.38 us  5
=======  ========  ======================  =======  ====

The time step is the preset's fraction of the Rayleigh time T_R of a 10 mm sphere at 1170 kg/m^3,
nu = 0.35: 25 % at smoke, 20 % otherwise. ``smoke``'s modulus is the softest at which the fills
with liquid-bridge cohesion run without a runaway overlap; ``smoke`` keeps the plate's 500 pieces
(with fewer, the 40 mm bed of rods lying flat stands almost vertical when the plate goes, and there
is no slope to measure). What one run of each preset costs, and how the presets came to be, is
recorded in ``studies/benchmarks/PERF.md`` ("Fidelity presets").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from warpdem.errors import SceneError
from warpdem.materials import rayleigh_time_step
from warpdem.stalk_constants import STALK_DIAMETER, STALK_POISSON, STALK_SHEAR_MODULUS
from warpdem.values import require_positive

__all__ = [
    "with_overrides",
    "RIG_DEFAULTS",
    "RULE_FIELDS",
    "CAP_OF_KIND",
    "stage_cap",
    "piece_count",
    "Fidelity",
    "PRESETS",
    "PAPER_CLUMPS",
    "PAPER_REPLICATES",
    "get_fidelity",
]

PAPER_CLUMPS = 500
"""Pieces per test in the paper (section 2.2)."""
PAPER_REPLICATES = 5
"""Repeats per test in the paper."""
_DENSITY_CENTRE = 1170.0

RIG_DEFAULTS = {
    "settle_ke_ratio": 1e-5,
    "settle_checks": 5,
    "fill_cap": 3.0,
    "swap_cap": 1.0,
    "final_cap": 3.0,
    "check_interval": 0.01,
    "frame_interval": 0.5,
    "pixel_size": 5e-4,
}
"""The stopping rules of a procedure without a USD rig, and those of the packaged rigs
(``assets/cylinder_lift.usda``, ``plate_draw.usda``, ``drop_test.usda``, ``throw_test.usda`` author
the same values; the free-flight rigs settle nothing, their flight stage has its own cap)."""
RULE_FIELDS = tuple(RIG_DEFAULTS)
"""The :class:`Fidelity` fields that are the rig's unless the preset sets them (``None``)."""


@dataclass(frozen=True)
class Fidelity:
    """How much of the paper's test a run reproduces, and the run's stopping rules."""

    name: str
    """Preset name (``smoke``, ``quick``, ``paper``) or a user's own."""
    shear_modulus: float
    """Shear modulus of the stalk [Pa] (paper: 0.69e9); sets the time step."""
    clump_count: int
    """Pieces in a cylinder-lifting test (paper: 500)."""
    plate_clump_count: int
    """Pieces in a plate-drawing test (paper: not given; ``rigs.md`` §2 proposes 500)."""
    replicates: int
    """Repeats with different seeds (paper: 5)."""
    settle_ke_ratio: float | None = None
    """Rest criterion (None: the rig's): kinetic energy per clump below this fraction of ``m g d``
    (m the mean clump mass, d the sphere diameter) at ``settle_checks`` checks in a row. 1e-5 is a
    mean speed of about
    sqrt(2e-5 g d) = 1.4 mm/s: above the jitter of a resting pile under the standard rolling
    friction (about 1e-7 m g d at G = 1e6 Pa), far below any flow."""
    settle_checks: int | None = None
    """Consecutive checks the rest criterion must hold (the packaged rigs: 5 x ``check_interval``
    = 0.05 s); None: the rig's."""
    fill_cap: float | None = None
    """Longest settling of the fill before the steel moves [s] (a SettleWarning when reached);
    None: the rig's fill stage's cap (3 s in the packaged rigs)."""
    swap_cap: float | None = None
    """Longest settling after the fill tube (or the raised box walls) is cut to the rig's height
    [s]; pieces above the rim roll off meanwhile. None: the rig's (1 s)."""
    final_cap: float | None = None
    """Longest settling of the pile after the steel stopped [s]; None: the rig's (3 s)."""
    check_interval: float | None = None
    """Simulated time between two rest checks (kinetic-energy reads) [s]; None: the rig's (0.01 s)."""
    frame_interval: float | None = None
    """Simulated time between two frames while the steel moves [s]; None: the rig's (0.5 s)."""
    pixel_size: float | None = None
    """Pixel size of the rendered silhouettes [m/px]; None: the rig's measurement's (5e-4)."""
    rayleigh_fraction: float = 0.2
    """Time step as a fraction of the Rayleigh time (EDEM's default 20 %)."""
    max_overlap_fraction: float = 0.25
    """The runaway guard (:class:`~warpdem.scene.SolverSettings` ``max_overlap_fraction``): a run
    stops when a contact overlaps by more than this fraction of the smaller radius. Softened
    stalks overlap more in the fill's impacts (pieces fall up to a metre into the tube): at
    G = 3e6 Pa and restitution 0.7, 500 pieces peak between 0.25 and 0.3 r and then settle normally
    (measured on a Plackett-Burman corner), so a soft preset may raise it; a run that blows up
    numerically overlaps far beyond either."""

    def __post_init__(self):
        pre = "Fidelity"
        require_positive(self, ("shear_modulus",), "must be a finite number > 0")
        rules = ("settle_ke_ratio", "fill_cap", "swap_cap", "final_cap", "check_interval")
        rules += ("frame_interval", "pixel_size")
        require_positive(
            self,
            [k for k in rules if getattr(self, k) is not None],
            "must be a finite number > 0 (or None: the rig's)",
        )
        for k in ("clump_count", "plate_clump_count", "replicates", "settle_checks"):
            v = getattr(self, k)
            if k == "settle_checks" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise SceneError(f"{pre}.{k}", v, "must be an integer >= 1")
        if not 0 < self.rayleigh_fraction <= 1:
            raise SceneError(f"{pre}.rayleigh_fraction", self.rayleigh_fraction, "must lie in (0, 1]")
        if not 0 < self.max_overlap_fraction <= 0.5:
            raise SceneError(
                f"{pre}.max_overlap_fraction",
                self.max_overlap_fraction,
                "must lie in (0, 0.5] (the runaway guard)",
            )

    def time_step(self, density: float = _DENSITY_CENTRE) -> float:
        """The time step of this preset [s] for stalk spheres of ``density`` [kg/m^3]."""
        t_r = rayleigh_time_step(0.5 * STALK_DIAMETER, density, self.shear_modulus, STALK_POISSON)
        return self.rayleigh_fraction * t_r

    def describe(self) -> list[str]:
        """What this preset changes against the paper, one line each, then what it keeps."""
        lines = [f"fidelity {self.name!r}:"]
        dt = self.time_step()
        dt_paper = replace(self, shear_modulus=STALK_SHEAR_MODULUS).time_step()
        if self.shear_modulus != STALK_SHEAR_MODULUS:
            ratio = STALK_SHEAR_MODULUS / self.shear_modulus
            softer = f"{ratio:.3g}x softer" if ratio > 1 else f"{1 / ratio:.3g}x stiffer"
            lines.append(
                f"  changed: stalk shear modulus {self.shear_modulus:.3g} Pa instead of the paper's "
                f"{STALK_SHEAR_MODULUS:.3g} Pa ({softer}); time step {dt * 1e6:.3g} us instead of "
                f"{dt_paper * 1e6:.3g} us ({self.rayleigh_fraction:.0%} of the Rayleigh time)"
            )
        else:
            lines.append(
                f"  kept: stalk shear modulus {STALK_SHEAR_MODULUS:.3g} Pa (time step {dt * 1e6:.3g} us)"
            )
        if self.clump_count != PAPER_CLUMPS:
            lines.append(f"  changed: {self.clump_count} pieces per cylinder-lifting test instead of 500")
        else:
            lines.append("  kept: 500 pieces per cylinder-lifting test")
        # the paper gives no count for the plate-drawing box: rigs.md §2 proposes the same 500
        if self.plate_clump_count != PAPER_CLUMPS:
            lines.append(
                f"  changed: {self.plate_clump_count} pieces per plate-drawing test instead of 500 "
                "(rigs.md §2; the paper gives none)"
            )
        else:
            lines.append("  kept: 500 pieces per plate-drawing test (rigs.md §2; the paper gives none)")
        if self.replicates != PAPER_REPLICATES:
            lines.append(
                f"  changed: {self.replicates} replicate(s) instead of the paper's {PAPER_REPLICATES}"
            )
        else:
            lines.append(f"  kept: {PAPER_REPLICATES} replicates")
        lines.append(
            "  kept: rig geometry (cylinder ID 120 x 240 mm, 3 mm wall; plate box 250 x 150 x 250 mm), "
            "piece templates (10 mm spheres, 30-50 mm, 20 % each), lift/draw speed 50 mm/s, "
            "Hertz-Mindlin (no slip) with standard rolling friction, steel G 79.4 GPa"
        )
        if self.max_overlap_fraction != 0.25:
            lines.append(
                f"  changed: runaway guard at {self.max_overlap_fraction:g} x the sphere radius "
                "instead of 0.25"
            )
        if any(getattr(self, k) is None for k in RULE_FIELDS):
            set_ = [f"{k} {getattr(self, k):g}" for k in RULE_FIELDS if getattr(self, k) is not None]
            lines.append(
                "  stopping rules: the rig's (its stages' caps, rest criterion and frames)"
                + (f", but {', '.join(set_)}" if set_ else "")
            )
            return lines
        lines.append(
            f"  stopping rules: at rest when KE per clump < {self.settle_ke_ratio:g} m g d at "
            f"{self.settle_checks} checks in a row, every {self.check_interval:g} s; "
            f"caps fill {self.fill_cap:g} s, swap {self.swap_cap:g} s, final {self.final_cap:g} s"
        )
        return lines

    def resolved(self, rules: dict | None = None) -> Fidelity:
        """This preset with every ``None`` stopping rule (:data:`RULE_FIELDS`) taken from ``rules``
        (a rig's: :func:`warpdem.procedures.rig.rig_rules`), else from :data:`RIG_DEFAULTS`; the
        name is kept. What a run uses and records."""
        rules = {**RIG_DEFAULTS, **(rules or {})}
        fill = {k: rules[k] for k in RULE_FIELDS if getattr(self, k) is None}
        return replace(self, **fill) if fill else self

    def to_dict(self) -> dict:
        """JSON-ready fields, the derived time step and :meth:`describe`'s lines."""
        out = asdict(self)
        out["time_step_s"] = self.time_step()
        out["describe"] = self.describe()
        return out

    def with_(self, **changes) -> Fidelity:
        """A copy with some fields changed (give it a new ``name`` if it is no longer the preset)."""
        return replace(self, **changes)


PRESETS: dict[str, Fidelity] = {
    "smoke": Fidelity(
        "smoke",
        shear_modulus=3e6,
        clump_count=200,
        plate_clump_count=500,
        replicates=1,
        fill_cap=1.5,
        swap_cap=0.5,
        final_cap=1.0,
        rayleigh_fraction=0.25,
    ),
    "quick": Fidelity("quick", shear_modulus=1e7, clump_count=500, plate_clump_count=500, replicates=1),
    "paper": Fidelity(
        "paper",
        shear_modulus=STALK_SHEAR_MODULUS,
        clump_count=PAPER_CLUMPS,
        plate_clump_count=PAPER_CLUMPS,
        replicates=PAPER_REPLICATES,
    ),
}
"""The three presets by name."""


CAP_OF_KIND = {"fill": "fill_cap", "swap": "swap_cap", "trim": "swap_cap", "final": "final_cap"}
"""Stage kind -> the :class:`Fidelity` field that caps it (a 'settle' stage keeps its own cap)."""


def stage_cap(fidelity: Fidelity | None, kind: str, cap: float) -> float:
    """The cap [s] of a settling stage of ``kind`` whose rig says ``cap``: the preset's field of
    :data:`CAP_OF_KIND` where the preset sets it (not None), else ``cap``."""
    field_name = CAP_OF_KIND.get(kind)
    value = getattr(fidelity, field_name, None) if (fidelity is not None and field_name) else None
    return float(cap) if value is None else float(value)


def piece_count(fidelity: Fidelity | None, count: int, which: str = "clump_count") -> int:
    """The pieces a rig's fill places when the rig says ``count``: the preset's ``which``
    (``clump_count`` or ``plate_clump_count``) where it differs from the paper's 500
    (:data:`PAPER_CLUMPS`), else ``count`` (``quick`` and ``paper`` keep the rig's count)."""
    if fidelity is None:
        return int(count)
    n = int(getattr(fidelity, which))
    return int(count) if n == PAPER_CLUMPS else n


def get_fidelity(fidelity: str | Fidelity) -> Fidelity:
    """A preset by name, or a :class:`Fidelity` as is; SceneError for an unknown name."""
    if isinstance(fidelity, Fidelity):
        return fidelity
    if isinstance(fidelity, str) and fidelity in PRESETS:
        return PRESETS[fidelity]
    raise SceneError("fidelity", fidelity, f"must be one of {list(PRESETS)} or a Fidelity")


def with_overrides(fidelity: str | Fidelity, overrides: dict | None) -> Fidelity:
    """The preset ``fidelity`` with some fields changed (``Fidelity`` field names), renamed
    ``<name>*`` when any is given, so that records show it is no longer the preset."""
    fid = get_fidelity(fidelity)
    return fid.with_(name=f"{fid.name}*", **overrides) if overrides else fid
