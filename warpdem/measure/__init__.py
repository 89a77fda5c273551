"""Measurements on frames or photos (never on the engine): the angle of repose, as the paper
measured it, the plate-drawing test's slope, and the throwing uniformity.

- :func:`measure_angle_from_spheres`: side silhouettes of a pile of spheres, the paper's line fit;
- :func:`measure_angle_from_image`: the same pipeline on photos of a real pile (scale-free);
- :func:`measure_angle_heightmap`: an independent 3-D check (the radial slope of a height map);
- :func:`measure_angle_surface`: the whole pile's surface in one fit (all azimuths, the least noisy);
- :func:`measure_box_slope`: the slope left in a plate-drawing box (side view and height map);
- :func:`check_angle`: the refusals (a wall, no pile silhouette, views that disagree);
- :mod:`warpdem.measure.uniformity`: the throwing uniformity Y (Eqs. 5-6) of where pieces landed;
- :func:`load_frame`, :func:`render_silhouette`, :func:`write_picture`: inputs and the picture.

Every fit is :mod:`warpdem.measure.fits`' robust line; frames are read through
:mod:`warpdem.io.frames`. ``docs/measure.md`` says what each instrument measures and refuses.
"""

from warpdem.measure.box import box_spheres, measure_box_slope
from warpdem.measure.checks import MeasurementRefused, angle_refusals, check_angle
from warpdem.measure.images import (
    Frame,
    Silhouette,
    ground_connected,
    load_frame,
    read_image,
    render_silhouette,
    select_spheres,
)
from warpdem.measure.repose import (
    HeightMapResult,
    ReposeResult,
    ViewAngle,
    draw_result,
    measure_angle_from_image,
    measure_angle_from_spheres,
    measure_angle_heightmap,
    measure_angle_surface,
    write_picture,
)

__all__ = [
    "Frame",
    "Silhouette",
    "load_frame",
    "read_image",
    "render_silhouette",
    "select_spheres",
    "ground_connected",
    "HeightMapResult",
    "ReposeResult",
    "ViewAngle",
    "draw_result",
    "measure_angle_from_image",
    "measure_angle_from_spheres",
    "measure_angle_heightmap",
    "measure_angle_surface",
    "write_picture",
    "box_spheres",
    "measure_box_slope",
    "MeasurementRefused",
    "angle_refusals",
    "check_angle",
]
