"""USD scenes and exports: the only part of warpdem that imports ``pxr``.

Importing this package registers warpdem's codeless applied API schemas (``schema/plugInfo.json``
and ``schema/generatedSchema.usda``: WarpDemSceneAPI, WarpDemProcedureAPI, WarpDemMaterialAPI,
WarpDemMaterialPairAPI, WarpDemClumpAPI, WarpDemWallAPI, WarpDemMotionAPI, WarpDemFactoryAPI, and a
test rig's WarpDemStageAPI and WarpDemMeasurementAPI: :mod:`warpdem.usd.rig`) with
USD's plugin registry. That has to happen before the first stage is opened or the schema registry
is used (usd-core 26.11 otherwise answers "Cannot find a valid schema"), hence here, at import. When
``pxr`` opened a stage first, USD ignores the late registration; warpdem then still reads and
writes its attributes (it reads the schema file itself, and records applied schemas as list-op
metadata) and warns once, but ``prim.HasAPI("WarpDem...")`` answers False in that process.

* :func:`load_stage` reads a stage into a :class:`StageDescription` (plain dataclasses: what the
  file says); :func:`load_scene` turns it into a :class:`~warpdem.scene.Scene` (and the test
  procedure; a timed factory, ``warpdem:factory:rate`` > 0, releases its pieces in batches that are
  parked until then, :mod:`warpdem.usd.factory`) or raises :class:`~warpdem.errors.InputError`
  naming the file, prim, attribute and value.
* :func:`export_scene` writes a Scene as a stage that :func:`load_scene` reads back;
  :func:`write_frames_usd` writes a run's frames as a PointInstancer animation;
  :func:`read_frames_usd` reads such a file back.
"""

from __future__ import annotations

from pathlib import Path

from pxr import Plug

SCHEMA_DIR = Path(__file__).resolve().parent / "schema"
"""Folder of warpdem's codeless schema plugin (plugInfo.json + generatedSchema.usda)."""

if not (SCHEMA_DIR / "plugInfo.json").is_file():  # a broken install: say so before USD does
    raise ImportError(f"warpdem.usd: schema plugin missing at {SCHEMA_DIR} (reinstall warpdem)")
Plug.Registry().RegisterPlugins(str(SCHEMA_DIR))

from warpdem.usd.export import export_scene, read_frames_usd, write_frames_usd  # noqa: E402
from warpdem.usd.factory import FactoryDescription, place_factory  # noqa: E402
from warpdem.usd.load import (  # noqa: E402
    LoadedScene,
    MeshWallDescription,
    Procedure,
    StageDescription,
    load_scene,
    load_stage,
    schema_attributes,
)
from warpdem.usd.stage import SCHEMA_NAMES, schema_registered  # noqa: E402

if not schema_registered():
    import warnings

    warnings.warn(
        "warpdem.usd was imported after pxr opened a stage, so USD ignores warpdem's schemas in this "
        "process; loading and exporting still work (import warpdem.usd first to avoid this)",
        stacklevel=2,
    )

__all__ = [
    "SCHEMA_DIR",
    "SCHEMA_NAMES",
    "load_stage",
    "load_scene",
    "LoadedScene",
    "StageDescription",
    "MeshWallDescription",
    "Procedure",
    "FactoryDescription",
    "place_factory",
    "schema_attributes",
    "export_scene",
    "write_frames_usd",
    "read_frames_usd",
    "usd_version",
]


def usd_version() -> str:
    """The usd-core version (``"26.11"``-like), for a run's record."""
    from pxr import Usd

    return ".".join(map(str, Usd.GetVersion()))
