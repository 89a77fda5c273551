"""The ``warpdem`` command: one entry point, subcommands discoverable from ``--help``.

Errors: a deliberate error (:class:`~warpdem.errors.WarpDemError`) or a bad option prints one message
naming the value and what is allowed, no traceback. Exit status: 0 done, 2 bad input or usage,
3 simulations failed (no verdict: the failed runs are listed with their errors). With ``--json`` the
error is a JSON object on stdout, in place of the result (:func:`warpdem.errors.error_object`)."""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from warpdem import __version__
from warpdem.commands import COMMAND_MODULES
from warpdem.errors import WarpDemError, error_object

ERRORS_EPILOG = """\
exit status: 0 done; 2 bad input or usage; 3 simulations failed (no verdict is given; the failed runs
are listed with their errors). With --json every error is printed on stdout as one JSON object,
{"error": {"type", "message", "exit_code", "command", ...}}, instead of the result; a command whose
runs failed adds "runs", "runs_failed" and "failed" [{test, conditions, seed, key, error}].
"""


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as JSON when the command line asks for ``--json``."""

    json_errors = False

    def error(self, message: str):
        if _Parser.json_errors:
            exc = WarpDemError(f"{self.prog}: {message}")
            _print_error(exc, self.prog.partition(" ")[2] or None, as_json=True, type_name="UsageError")
            sys.exit(2)
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="warpdem",
        description="DEM simulator and calibration workbench on NVIDIA Warp (CPU by default, CUDA when "
        "asked).",
        epilog=ERRORS_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"warpdem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _print_error(exc: BaseException, command, *, as_json: bool, type_name: str | None = None) -> None:
    if as_json:
        obj = error_object(exc, command)
        if type_name:
            obj["error"]["type"] = type_name
        print(json.dumps(obj, indent=1, default=str))
    else:
        print(f"warpdem {command}: error: {exc}", file=sys.stderr)


def _command_name(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """The (sub)command words of ``argv``: "simulate", "measure angle", "doe analyze"."""
    words = []
    for token in argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or token not in subs[0].choices:
            break
        words.append(token)
        parser = subs[0].choices[token]
    return " ".join(words) or None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    _Parser.json_errors = "--json" in argv
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except WarpDemError as exc:
        name = _command_name(parser, [a for a in argv if not a.startswith("-")]) or args.command
        _print_error(exc, name, as_json=bool(getattr(args, "json", False)))
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
