"""The ``warpdem`` command: one entry point, subcommands discoverable from ``--help``."""

from __future__ import annotations

import argparse
import importlib
import sys

from warpdem import __version__
from warpdem.commands import COMMAND_MODULES
from warpdem.errors import WarpDemError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpdem",
        description="DEM simulator and calibration workbench on NVIDIA Warp (CPU by default, CUDA when asked).",
    )
    parser.add_argument("--version", action="version", version=f"warpdem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except WarpDemError as exc:
        print(f"warpdem {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
