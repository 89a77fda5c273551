"""Triangle-mesh walls: the same physics as the analytic walls they replace."""

import numpy as np
import pytest
import trimesh
from helpers import grid_mesh, soft_scene, sphere

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation
from warpdem.errors import SceneError
from warpdem.scene import Box, MeshWall, Plane


def _grid_plane(n=6, half=0.05):
    """A flat square of 2 n^2 triangles at z = 0, facing +z."""
    return grid_mesh(n, half)


@pytest.mark.parametrize("where", [(0.001, 0.002), (0.0, 0.0), (1 / 60, 0.0)])
def test_sphere_on_triangulated_plane_rebounds_as_on_the_analytic_plane(where):
    """Oblique spinning impact on a plane of many triangles (centre over a face, a vertex, an edge):
    one contact, and the rebound velocity and spin equal the analytic plane's within 1 %."""
    out = []
    for mesh in (False, True):
        scene = soft_scene(
            gravity=(0, 0, 0), plane=False, friction=0.3, restitution=0.6, rolling_model="none", dt=2e-6
        )
        if mesh:
            v, t = _grid_plane()
            scene.add_wall(MeshWall(material="w", vertices=v, triangles=t))
        else:
            scene.add_wall(Plane(material="w"))
        scene.add_body(
            sphere(),
            (where[0], where[1], 0.00501),
            "p",
            velocity=(0.3, 0.1, -1.0),
            angular_velocity=(5, -3, 2),
        )
        sim = Simulation(scene)
        contacts = 0
        for _ in range(40):
            sim.step(100)
            contacts = max(contacts, sim.solver.diagnostics().contacts)
        out.append((sim.body_velocities()[0], sim.body_angular_velocities()[0], contacts))
    (v0, w0, c0), (v1, w1, c1) = out
    assert c0 == c1 == 1
    assert np.linalg.norm(v1 - v0) < 0.01 * np.linalg.norm(v0)
    assert np.linalg.norm(w1 - w0) < 0.01 * np.linalg.norm(w0)


def test_mesh_box_holds_a_pile_like_the_analytic_box():
    """A clump pile in an open box made of a triangle mesh settles like the same box of plates."""

    def run(mesh: bool):
        scene = soft_scene(friction=0.5, rolling=0.05, restitution=0.3, plane=not mesh)
        if mesh:
            box = trimesh.creation.box(extents=(0.12, 0.12, 0.1))
            box.apply_translation((0, 0, 0.05))
            # keep the floor and the four sides, drop the lid; the inside faces the particles
            keep = ~np.isclose(box.triangles_center[:, 2], 0.1)
            scene.add_wall(MeshWall(material="w", vertices=box.vertices, triangles=box.faces[keep][:, ::-1]))
        else:
            for x, y, hx, hy in (
                (0.065, 0, 0.005, 0.07),
                (-0.065, 0, 0.005, 0.07),
                (0, 0.065, 0.07, 0.005),
                (0, -0.065, 0.07, 0.005),
            ):
                scene.add_wall(Box(material="w", half_extents=(hx, hy, 0.05), position=(x, y, 0.05)))
        rng = np.random.default_rng(4)
        tpl = scene.add_template(ClumpTemplate.stalk(0.030))
        for k in range(40):
            scene.add_body(
                tpl,
                (rng.uniform(-0.035, 0.035), rng.uniform(-0.035, 0.035), 0.01 + 0.011 * k),
                "p",
                orientation=(0, 0, np.sin(k), np.cos(k)),
            )
        sim = Simulation(scene)
        sim.run(0.8)
        return sim.sphere_positions(), sim.history[-1].kinetic_energy

    p_mesh, ke_mesh = run(True)
    p_box, ke_box = run(False)
    for p in (p_mesh, p_box):
        assert np.all(np.abs(p[:, :2]) < 0.06) and np.all(p[:, 2] > 0.0)
    assert ke_mesh < 1e-4 and ke_box < 1e-4
    assert abs(p_mesh[:, 2].mean() - p_box[:, 2].mean()) < 0.1 * p_box[:, 2].mean()


def test_bad_meshes_are_refused():
    """Degenerate triangles and open meshes declared closed are refused with the wall named."""
    scene = soft_scene()
    v, t = _grid_plane(2)
    t_bad = t.copy()
    t_bad[3] = (0, 0, 1)
    with pytest.raises(SceneError, match=r"triangles\[3\].*degenerate"):
        scene.add_wall(MeshWall(material="w", vertices=v, triangles=t_bad, name="plate"))
    with pytest.raises(SceneError, match="watertight"):
        scene.add_wall(MeshWall(material="w", vertices=v, triangles=t, closed=True))
