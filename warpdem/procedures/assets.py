"""The packaged test rigs, written from their dataclasses' defaults into ``assets/``: the angle
tests' (:class:`~warpdem.procedures.CylinderRig`, :class:`~warpdem.procedures.PlateRig`, written by
:mod:`warpdem.usd.rig_assets`) and the free-flight tests' (:class:`~warpdem.procedures.DropRig`,
:class:`~warpdem.procedures.ThrowRig`, by :mod:`warpdem.usd.flight_assets`). The USD writers take a
rig; the defaults are the procedures', so this entry point lives here, above both::

    python -m warpdem.procedures.assets [assets]

Regenerate after changing a rig's default; the stalk templates and the throwing machine have their
own generator (``python -m warpdem.usd.assets``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from warpdem.procedures.cylinder_lift import CylinderRig
from warpdem.procedures.drop_test import DropRig
from warpdem.procedures.plate_draw import PlateRig
from warpdem.procedures.throw_test import ThrowRig
from warpdem.usd.flight_assets import write_drop_test, write_throw_test
from warpdem.usd.rig_assets import write_cylinder_lift, write_plate_draw

__all__ = ["write_rigs", "main"]


def write_rigs(folder: str | os.PathLike = "assets") -> list[Path]:
    """Write the four test rigs of their dataclasses' defaults into ``folder`` (next to the
    ``materials.usda`` and ``stalks.usda`` they reference); the paths written."""
    folder = Path(folder)
    return [
        write_cylinder_lift(folder / "cylinder_lift.usda", CylinderRig()),
        write_plate_draw(folder / "plate_draw.usda", PlateRig()),
        write_drop_test(folder / "drop_test.usda", DropRig()),
        write_throw_test(folder / "throw_test.usda", ThrowRig()),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m warpdem.procedures.assets", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("folder", nargs="?", default="assets", help="where to write (default: assets)")
    args = ap.parse_args(argv)
    print(*write_rigs(args.folder), sep="\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
