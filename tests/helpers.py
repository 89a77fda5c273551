"""Small scene builders shared by the engine tests, the calibration specification of a stand-in rig
shared by the command tests, and the USD file of a user's own rig of glass beads shared by the rig
tests (:func:`beads_rig`)."""

from __future__ import annotations

import textwrap
from pathlib import Path

from warpdem.clumps import ClumpTemplate
from warpdem.scene import Material, Plane, Scene, SolverSettings

SOFT = dict(density=2500.0, poisson=0.3, youngs_modulus=1.0e7)


def soft_scene(
    gravity=(0, 0, -9.81), friction=0.5, rolling=0.0, restitution=0.5, plane=True, **settings
) -> Scene:
    """One soft particle material "p" and a steel-like wall material "w" with their pairs set."""
    scene = Scene(gravity=gravity, settings=SolverSettings(**settings))
    scene.add_material(Material("p", **SOFT))
    scene.add_material(Material("w", density=7800, poisson=0.3, youngs_modulus=2e11))
    scene.set_interaction("p", "p", friction=friction, rolling_friction=rolling, restitution=restitution)
    scene.set_interaction("p", "w", friction=friction, rolling_friction=rolling, restitution=restitution)
    if plane:
        scene.add_wall(Plane(material="w", name="floor"))
    return scene


def sphere(r=0.005) -> ClumpTemplate:
    return ClumpTemplate.sphere(r)


def gated_world(friction: float, seed: int, pieces: int = 12, gate_start: float = 0.05) -> Scene:
    """A batched-world test scene: ``pieces`` 30 mm stalks stacked in a column on the floor next to a
    box gate that starts moving along +x at ``gate_start`` [s] (tests/test_batch.py,
    tests/test_bit_identical.py)."""
    import numpy as np

    from warpdem.scene import Box, Motion

    scene = soft_scene(friction=friction, rolling=0.05, restitution=0.4, dt=5e-5)
    scene.add_wall(
        Box(
            material="w",
            half_extents=(0.005, 0.05, 0.03),
            position=(0.04, 0, 0.03),
            motion=Motion.constant(velocity=(0.05, 0, 0), start=gate_start),
        )
    )
    rng = np.random.default_rng(seed)
    tpl = scene.add_template(ClumpTemplate.stalk(0.030))
    for k in range(pieces):
        scene.add_body(
            tpl,
            (rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.008 + 0.011 * k),
            "p",
            orientation=(0, 0, np.sin(k), np.cos(k)),
        )
    return scene


def grid_mesh(n: int = 6, half: float = 0.05, height=None):
    """A square of 2 n^2 triangles over [-half, half]^2 facing +z: (vertices (V, 3), triangles
    (T, 3)); ``height(x, y)`` lifts the vertices (default: flat at z = 0)."""
    import numpy as np

    g = np.linspace(-half, half, n + 1)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    x, y = xx.ravel(), yy.ravel()
    z = np.zeros(x.size) if height is None else height(x, y)
    t = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = (
                i * (n + 1) + j,
                (i + 1) * (n + 1) + j,
                (i + 1) * (n + 1) + j + 1,
                i * (n + 1) + j + 1,
            )
            t += [(a, b, c), (a, c, d)]
    return np.stack([x, y, z], axis=1), np.array(t)


RIG_MEASUREMENTS = """\
test,moisture,response,value,replicate
cylinder_lift,30,angle_deg,40.0,1
cylinder_lift,30,angle_deg,41.0,2
cylinder_lift,50,angle_deg,45.0,1
cylinder_lift,50,angle_deg,46.0,2
"""
"""Four cylinder-lift angles at two moistures (``meas.csv`` of :func:`rig_spec`)."""

RIG_SPEC = """\
[model]
fidelity = "{fidelity}"
seeds = 2
executor = "serial"

[tests.cylinder_lift]
procedure = "{procedure}"
responses = {{ angle_deg = "angle_deg" }}

[parameters]
{parameter} = "mus"

[free]
mus = {{ value = 0.45, bounds = {bounds}, step = 0.05 }}
"""


def rig_spec(
    folder: Path,
    name: str = "spec.toml",
    *,
    fidelity: str = "smoke",
    procedure: str = "rig:run",
    parameter: str = "static_friction_stalk_stalk",
    bounds: str = "[0.1, 1.5]",
) -> Path:
    """A calibration specification ``folder/name`` whose cylinder_lift test runs ``procedure`` (a
    stand-in rig: by default ``run`` of ``rig.py`` in ``folder``, which the caller writes) with one
    free parameter ``mus`` as ``parameter``, and its measurements ``folder/meas.csv``
    (:data:`RIG_MEASUREMENTS`). Returns the specification's path."""
    folder = Path(folder)
    (folder / "meas.csv").write_text(RIG_MEASUREMENTS)
    path = folder / name
    path.write_text(
        RIG_SPEC.format(fidelity=fidelity, procedure=procedure, parameter=parameter, bounds=bounds)
    )
    return path


# -- a user's own rig, USD only ----------------------------------------------------------------------
BEAD_MATERIALS = {
    "Beads": (2500, 0.25, 2e7),
    "Glass": (2500, 0.25, 2.6e10),
    "Steel": (7850, 0.3, 7.9e10),
}
"""The materials of :func:`beads_rig`: density [kg/m^3], Poisson's ratio, shear modulus [Pa]."""


def beads_rig(doc: str, prims: str, *, pairs: dict, scene_apis=("WarpDemSceneAPI",)) -> str:
    """The whole USD file of a user's own rig, written from scratch (no asset of warpdem's
    referenced): 8 mm glass beads (the one-sphere template ``/World/Beads/Prototypes/bead``, material
    ``/World/Materials/Beads``) and ``prims``, the rig's own prims under ``/World`` (its walls,
    factory, ``Procedure`` and ``Measurement``; USD text, indented as it is put under ``World``).

    ``doc``: the layer's doc string; ``pairs``: material name -> (static friction, rolling friction,
    restitution) of the beads against it (``"Beads"``: bead on bead); Beads and each material named
    there are defined from :data:`BEAD_MATERIALS`, with their pair prims ``beads_<name>``;
    ``scene_apis``: the PhysicsScene's API schemas (``WarpDemProcedureAPI`` for a rig with a rest
    criterion). tests/test_usd_rig.py (a lifting rig) and tests/test_flight_rigs.py (a drop rig)
    run theirs."""
    names = ["Beads"] + [n for n in pairs if n != "Beads"]
    materials = "".join(
        f"""
        def Material "{n}" (prepend apiSchemas = ["PhysicsMaterialAPI", "WarpDemMaterialAPI"])
        {{
            float physics:density = {BEAD_MATERIALS[n][0]:g}
            double warpdem:poissonsRatio = {BEAD_MATERIALS[n][1]:g}
            double warpdem:shearModulus = {BEAD_MATERIALS[n][2]:g}
        }}"""
        for n in names
    )
    pair_prims = "".join(
        f"""
        def Scope "beads_{n.lower()}" (prepend apiSchemas = ["WarpDemMaterialPairAPI"])
        {{
            rel warpdem:pair:materials = {_pair_targets(n)}
            float warpdem:pair:staticFriction = {mu_s:g}
            float warpdem:pair:rollingFriction = {mu_r:g}
            float warpdem:pair:restitution = {e:g}
        }}"""
        for n, (mu_s, mu_r, e) in pairs.items()
    )
    apis = ", ".join(f'"{a}"' for a in scene_apis)
    return f"""#usda 1.0
(
    defaultPrim = "World"
    doc = "{doc}"
    kilogramsPerUnit = 1
    metersPerUnit = 1
    upAxis = "Z"
)

def Xform "World"
{{
    def PhysicsScene "PhysicsScene" (prepend apiSchemas = [{apis}])
    {{
        vector3f physics:gravityDirection = (0, 0, -1)
        float physics:gravityMagnitude = 9.81
        uniform token warpdem:pairCombineMode = "none"
    }}

    def Scope "Materials"
    {{{materials}{pair_prims}
    }}

    def PointInstancer "Beads"
    {{
        rel prototypes = </World/Beads/Prototypes/bead>
        def Scope "Prototypes"
        {{
            def Xform "bead" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
            {{
                def Sphere "s" (prepend apiSchemas = ["PhysicsCollisionAPI"])
                {{
                    double radius = 0.004
                }}
            }}
        }}
    }}

{textwrap.indent(textwrap.dedent(prims).strip(), "    ")}
}}
"""


def _pair_targets(name: str) -> str:
    if name == "Beads":
        return "</World/Materials/Beads>"
    return f"[</World/Materials/Beads>, </World/Materials/{name}>]"
