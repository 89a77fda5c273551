"""Option values the commands share, checked when the command line is parsed: a bad value is an
argparse error (exit 2, naming the option, the value and what is allowed; JSON with ``--json``)
instead of a traceback from deep inside a run."""

from __future__ import annotations

import argparse
import re

__all__ = ["device_name", "local_device", "DEVICE_HELP"]

DEVICE_HELP = 'Warp device: "cpu" (default), "cuda" or "cuda:N" (a GPU of this machine)'
_DEVICE = re.compile(r"^(cpu|cuda|cuda:\d+)$")


def device_name(value: str) -> str:
    """``--device`` of runs that may execute elsewhere (a Dask cluster) as argparse ``type``:
    "cpu", "cuda" or "cuda:N"."""
    if not _DEVICE.match(value):
        raise argparse.ArgumentTypeError(
            f'{value!r} is not a Warp device: expected "cpu", "cuda" or "cuda:N" (N: a GPU index)'
        )
    return value


def local_device(value: str) -> str:
    """``--device`` of a run on this machine as argparse ``type``: :func:`device_name`, and the
    device present here."""
    if device_name(value) == "cpu":
        return value
    import warp as wp

    import warpdem.engine  # noqa: F401 - Warp quiet before it initialises

    present = [str(d) for d in wp.get_devices()]
    if not wp.is_cuda_available():
        raise argparse.ArgumentTypeError(f"{value!r}: no CUDA device on this machine (devices: {present})")
    if value != "cuda" and value not in present:
        raise argparse.ArgumentTypeError(f"{value!r}: no such device on this machine (devices: {present})")
    return value
