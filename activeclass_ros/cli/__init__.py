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
}


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="activeclass", description="Constrained active classification (HMMDP).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"{__name__}.{module_name}")
        p = sub.add_parser(name, help=module.__doc__.strip().splitlines()[0], description=module.__doc__)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
        print(f"activeclass {args.command}: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


