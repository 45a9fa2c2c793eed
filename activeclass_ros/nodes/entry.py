"""The ``main()`` of every node: ``--help``, start-up errors, spin, clean shutdown."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .lifecycle import ActivationRefused
from . import imports_done
from .params import ParameterError, Spec


#: A Sphinx cross-reference role (``:class:`~a.b.C```, ``:meth:`x <a.b.x>```) and an inline literal.
_ROLE = re.compile(r":[a-z]+:`(~?)([^`<]*?)\s*(?:<[^>]*>)?`")
_LITERAL = re.compile(r"``([^`]*)``")


def plain_text(docstring: str) -> str:
    """A docstring as a terminal shows it: Sphinx roles reduced to their name (``~a.b.C`` to ``C``)
    and ``literal`` to 'literal'."""
    def role(match: re.Match) -> str:
        short, target = match.groups()
        return target.rsplit(".", 1)[-1] if short else target

    return _LITERAL.sub(r"'\1'", _ROLE.sub(role, docstring))


def parameter_help(specs: tuple[Spec, ...]) -> str:
    lines = ["parameters (--ros-args -p name:=value, or --params-file FILE):"]
    for spec in specs:
        default = "[]" if isinstance(spec.default, Parameter.Type) else repr(spec.default)
        lines.append(f"  {spec.name} (default {default}): {spec.description}")
    return "\n".join(lines)


def parse_node_arguments(name: str, description: str, specs: tuple[Spec, ...],
                         args: list[str] | None = None) -> list[str]:
    """Answer ``-h``/``--help`` (and reject other non-ROS arguments); the full argv for rclpy."""
    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog=name, description=plain_text(description), epilog=parameter_help(specs),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(remove_ros_args(argv)[1:])
    return argv


def run_node(make_node: Callable[[], Node], name: str, description: str, specs: tuple[Spec, ...],
             args: list[str] | None = None) -> int:
    """Build the node and spin it until Ctrl-C or an external shutdown; the exit status.

    Non-ROS arguments are only ``-h``/``--help``; an invalid parameter, or a namesake on the
    graph that refuses the autostart's activation, logs one fatal line and returns 2.  SIGINT or SIGTERM at any moment, while the node is still being built (the
    classifier's warm-up) included, is a clean stop: status 0, no traceback.
    """
    imports_done()
    argv = parse_node_arguments(name, description, specs, args)
    rclpy.init(args=argv)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, ActivationRefused) as err:
        rclpy.logging.get_logger(name).fatal(str(err))
        return 2
    except Exception:
        if rclpy.ok():
            raise
        # a signal shut the context down under the node (rclpy's handler): whatever failed after
        # that (creating a subscription during warm-up, ...) is the interrupted start, not an error
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
