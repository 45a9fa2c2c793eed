"""The ``activeclass`` command line: one module per subcommand, registered in :data:`COMMANDS`.

Every error is reported as one line on stderr with a non-zero exit status, never a traceback
(set ``ACTIVECLASS_DEBUG=1`` to see one).  Exit statuses, the same for every command
(docs/recording.md, "Exit status"):

* :data:`EXIT_OK` (0) -- done, nothing lost;
* :data:`EXIT_DATA_LOST` (1) -- done (the output written, the report printed), but part of the
  input could not be read; what was lost is said on stderr;
* :data:`EXIT_BAD_INPUT` (2) -- bad input or usage, or an output refused: one error line, nothing written;
* :data:`EXIT_INTERNAL` (3) -- an internal error (a bug): one line naming the exception;
* :data:`EXIT_DIFFERS` (4) -- ``replay --check``: the replay differs from the recording;
* 130 / 143 -- interrupted (SIGINT / SIGTERM); temporary outputs are removed.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

EXIT_OK = 0
EXIT_DATA_LOST = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_DIFFERS = 4
EXIT_TERMINATED = 128 + signal.SIGTERM

#: Subcommand name -> module under ``activeclass_ros.cli`` with ``add_arguments(p)`` and ``run(args)``.
COMMANDS = {
    "solve": "solve",
    "evaluate": "evaluate",
    "demo": "demo",
    "export": "export",
    "fit": "fit",
    "experiment": "experiment",
    "replay": "replay",
    "view": "view",
    "bag": "bag",
    "keys": "keys",
}


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class Terminated(BaseException):
    """SIGTERM, raised where the command is, so its ``finally`` blocks (temporary outputs) run."""


def _terminate(signum, frame) -> None:
    raise Terminated()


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
    previous = signal.signal(signal.SIGTERM, _terminate) if _main_thread() else None
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("activeclass: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("activeclass: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except (CommandError, ValueError, OSError) as err:  # ModelError is a ValueError
        if os.environ.get("ACTIVECLASS_DEBUG"):
            raise
        print(f"activeclass {args.command}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as err:  # noqa: BLE001 - the CLI promises one line, not a traceback
        if os.environ.get("ACTIVECLASS_DEBUG"):
            raise
        from ..scaleout.engine import is_interrupt
        if is_interrupt(err):  # Ctrl-C inside a compiled kernel call, outside a run that reports it
            print("activeclass: interrupted", file=sys.stderr)
            return 130
        print(f"activeclass {args.command}: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


