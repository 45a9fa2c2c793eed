"""The ``activeclass`` command line: one module per subcommand, registered in :data:`COMMANDS`.

Every error is reported as one line on stderr with a non-zero exit status, never a traceback
(set ``ACTIVECLASS_DEBUG=1`` to see one).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: Subcommand name -> module under ``activeclass_ros.cli`` with ``add_arguments(p)`` and ``run(args)``.
COMMANDS = {
    "solve": "solve",
    "evaluate": "evaluate",
    "demo": "demo",
    "export": "export",
    "experiment": "experiment",
    "replay": "replay",
    "view": "view",
    "bag": "bag",
}


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors are one line (``activeclass solve: error: ...``), exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command`` given, only that subcommand's module is imported.

    Subcommand modules import their heavy dependencies (rclpy, rerun, numba) lazily, but a
    plain ``activeclass solve`` should not even import the others' modules.
    """
    parser = _OneLineParser(prog="activeclass", description="Constrained active classification (HMMDP).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_OneLineParser)
    for name, module_name in COMMANDS.items():
        if command is not None and name != command:
            sub.add_parser(name)
            continue
        module = importlib.import_module(f"{__name__}.{module_name}")
        p = sub.add_parser(name, help=module.__doc__.strip().splitlines()[0].replace("%", "%%"), description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = argv[0] if argv and argv[0] in COMMANDS else None
    try:  # building the parser imports the subcommand (numba, rclpy: seconds): Ctrl-C may come then
        args = build_parser(command).parse_args(argv)
    except KeyboardInterrupt:
        print("activeclass: interrupted", file=sys.stderr)
        return 130
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("activeclass: interrupted", file=sys.stderr)
        return 130
    except (CommandError, ValueError, OSError) as err:  # ModelError is a ValueError
        if os.environ.get("ACTIVECLASS_DEBUG"):
            raise
        print(f"activeclass {args.command}: error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 - the CLI promises one line, not a traceback
        if os.environ.get("ACTIVECLASS_DEBUG"):
            raise
        from ..scaleout.engine import is_interrupt
        if is_interrupt(err):  # Ctrl-C inside a compiled kernel call, outside a run that reports it
            print("activeclass: interrupted", file=sys.stderr)
            return 130
        print(f"activeclass {args.command}: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


