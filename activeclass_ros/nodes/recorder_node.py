"""Recorder node: writes every activeclass topic to an MCAP bag (ROS 2 profile) as it arrives.

Subscriptions are raw (``raw=True``): the serialized CDR bytes go into the bag untouched,
with the time the recorder takes the message as log time (its clock: the bag player's ``/clock``
with ``use_sim_time:=true``; never earlier than the previous one, so the file is in log-time
order, as rosbag2 writes it) and the source time as publish time.
``output`` ending in ``.mcap`` is one MCAP file; any other name is a rosbag2 directory
(``metadata.yaml`` written at the end, split every ``max_file_size`` bytes when that is set).
The bag is written as ``<output>.partial`` and renamed to ``output`` when the recorder
finishes, so an existing output (refused unless ``force`` is true) is replaced only by a
finished recording; after a SIGKILL the ``.partial`` is what ``activeclass bag recover`` takes.  The bag starts
with the run metadata (:mod:`activeclass_ros.bag.metadata`) built from the same scenario
parameters as the simulator and the classifier, and is flushed every ``flush_interval``
seconds, so a recorder killed with SIGKILL loses at most that much
(``activeclass bag recover`` completes the file).  SIGINT/SIGTERM finish it cleanly.

A recorder that falls behind (stalled, starved of CPU) loses what the keep-last publishers
overwrote before it took them; the publishers' sequence numbers show every such gap
(:class:`~activeclass_ros.online.sequence_gaps.SequenceGaps`): each is logged, counted per
topic with its time span, and the account is written into the bag as the
:data:`~activeclass_ros.bag.metadata.GAPS_RECORD` metadata record when the recorder finishes,
which ``activeclass bag info`` states (a bag with a gap is never "complete").  On shutdown the
recorder first takes what its subscriptions still hold.

A write that fails (``ENOSPC``: the disk is full) ends the recording: the recorder says in one
error line what failed, which ``.partial`` file holds what was written and the command that
recovers it, closes what it can, and exits with status :data:`RECORDING_FAILED` (no traceback).

Parameters: the problem selection of the other nodes (``scenario``, ``model_path``,
``overrides``), ``output`` (the .mcap file or rosbag2 directory), ``force``, ``max_file_size``,
``planner``, ``seed``, ``run_parameters`` (``key=value`` strings stored in the metadata) and
``flush_interval``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from . import ros_interface as ri
from ..bag.errors import BagError
from ..bag.metadata import GAPS_RECORD, RUN_RECORD, gaps_record
from ..bag.scenario import run_metadata
from ..bag.writer import DEFAULT_FLUSH_INTERVAL, is_directory_form, offered_qos_profiles, open_writer
from ..files.outputs import check_output, partial_path, replace_output
from ..core.model import ModelError
from ..domains.scenarios import parse_overrides
from ..online.sequence_gaps import SequenceGaps
from .entry import parse_node_arguments
from .params import PROBLEM_SPECS, ParameterError, Spec, declare

NODE_NAME = "recorder"
#: Scheduling priority below the loop's nodes: on a busy machine the simulator and classifier get
#: the CPU first; the recorder only has to keep up (its reliable queues hold 50 messages a topic).
NICENESS = 5
#: Exit status of a recorder whose recording failed (a write error: disk full).
RECORDING_FAILED = 3
#: Seconds the recorder takes at most, at shutdown, for what its subscriptions still hold.
DRAIN_SECONDS = 5.0

RECORDER_SPECS = PROBLEM_SPECS + (
    Spec("output", "activeclass.mcap", "the bag to write: NAME.mcap, or a rosbag2 directory NAME"),
    Spec("force", False, "replace an existing output"),
    Spec("max_file_size", 0, "rosbag2 directory: start a new .mcap file after this many bytes (0: never)",
         low=0, high=2**62),
    Spec("planner", "", "planner of the recorded run (metadata only)"),
    Spec("seed", 0, "seed of the recorded run (metadata only)", low=0, high=2**31 - 1),
    Spec("run_parameters", Parameter.Type.STRING_ARRAY, "further key=value settings of the run (metadata only)"),
    Spec("flush_interval", DEFAULT_FLUSH_INTERVAL, "seconds between flushes: at most this is lost on a crash",
         low=0.01, high=60.0),
)


def channel_metadata(qos: QoSProfile) -> dict[str, str]:
    """rosbag2's ``offered_qos_profiles`` for a topic of :mod:`activeclass_ros.nodes.ros_interface`."""
    return {"offered_qos_profiles": offered_qos_profiles(
        reliable=qos.reliability == ReliabilityPolicy.RELIABLE,
        transient_local=qos.durability == DurabilityPolicy.TRANSIENT_LOCAL, depth=qos.depth,
        keep_all=qos.history == HistoryPolicy.KEEP_ALL)}


def recorder_parameters(output: str, *, scenario: str = "", model_path: str = "",
                        overrides: dict[str, Any] | None = None, planner: str = "", seed: int = 0,
                        run_parameters: dict[str, Any] | None = None, force: bool = False) -> dict[str, str]:
    """``name -> value`` of ``-p name:=value`` for a recorder of a run (``activeclass demo --record``).

    ``overrides`` must be the classifier's effective scenario overrides (its ``horizon``,
    ``cost_bound`` and ``thresholds`` parameters included) for ``activeclass replay`` to
    reproduce it; ``run_parameters`` should hold the classifier's ``samples`` and ``deadline``.
    """
    def array(items: dict[str, Any]) -> str:  # YAML flow sequence of quoted key=value strings
        return "[" + ", ".join(json.dumps(f"{k}={json.dumps(v)}") for k, v in items.items()) + "]"

    params = {"output": json.dumps(output), "planner": json.dumps(planner), "seed": str(int(seed)),
              "force": "true" if force else "false"}
    if overrides:  # an empty array has no type on the command line: leave the default
        params["overrides"] = array(overrides)
    if run_parameters:
        params["run_parameters"] = array(run_parameters)
    if scenario:
        params["scenario"] = json.dumps(scenario)
    if model_path:
        params["model_path"] = json.dumps(model_path)
    return params


def recorder_arguments(output: str, **run: Any) -> list[str]:
    """The ``--ros-args`` of :func:`recorder_parameters` (for ``python -m ...recorder_node``)."""
    args = ["--ros-args"]
    for name, value in recorder_parameters(output, **run).items():
        args += ["-p", f"{name}:={value}"]
    return args


def recorder_subscribed(node: Node) -> bool:
    """Whether a recorder node (seen from ``node``'s graph, in ``node``'s namespace) subscribes to
    every interface topic."""
    return all(any(info.node_name == NODE_NAME
                   for info in node.get_subscriptions_info_by_topic(node.resolve_topic_name(topic.name)))
               for topic in ri.TOPICS)


class RecordingFailed(Exception):
    """Writing the bag failed (the ``OSError`` is the cause): the recording ends."""


class RecorderNode(Node):
    """Raw subscriptions to :data:`~activeclass_ros.nodes.ros_interface.RECORDED_TOPICS` -> :class:`BagWriter`."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        values = declare(self, RECORDER_SPECS)
        try:
            run = run_metadata(values["model_path"] or values["scenario"], parse_overrides(list(values["overrides"])),
                               planner=values["planner"], seed=values["seed"],
                               parameters=parse_overrides(list(values["run_parameters"])))
        except (ModelError, BagError) as err:
            raise ParameterError(f"parameters scenario/model_path/overrides: {err}") from None
        self.output = Path(values["output"])
        try:
            check_output(self.output, force=values["force"])
            check_output(partial_path(self.output), force=values["force"])  # a crashed recording's data
            self.writer = open_writer(partial_path(self.output), metadata={RUN_RECORD: run.to_record()},
                                      flush_interval=values["flush_interval"], max_file_size=values["max_file_size"],
                                      directory=is_directory_form(self.output), file_stem=self.output.name)
        except ValueError as err:
            raise ParameterError(f"parameter output: {err} (for this node: -p force:=true)") from None
        except OSError as err:
            raise ParameterError(f"parameter output: cannot write {partial_path(self.output)}: "
                                 f"{err.strerror or err}") from None
        self._last_log_time = 0
        self.gaps = SequenceGaps()
        for topic in ri.RECORDED_TOPICS:  # the bag keeps the resolved name (/activeclass/..., /r1/activeclass/...)
            channel = self.writer.add_topic(self.resolve_topic_name(topic.name), topic.type_name,
                                            channel_metadata=channel_metadata(topic.qos))
            msg_type = message_class(topic.type_name)
            self.create_subscription(msg_type, topic.name, self._writer_for(channel, self.resolve_topic_name(topic.name)),
                                     topic.qos, raw=True)
        self.create_timer(values["flush_interval"], self.flush)
        self.get_logger().info(f"recording {len(ri.RECORDED_TOPICS)} topics of {run.scenario!r} to {values['output']}")

    def _writer_for(self, channel: int, topic: str):
        def write(data: bytes, info) -> None:  # log time: the node's clock (/clock with use_sim_time:=true)
            self._last_log_time = max(self.get_clock().now().nanoseconds, self._last_log_time)
            try:
                self.writer.write(channel, data, self._last_log_time, info["source_timestamp"])
            except OSError as err:
                raise RecordingFailed(err) from err
            lost = self.gaps.see(topic, (info.get("publisher_gid") or {}).get("data", b""),
                                 info.get("publication_sequence_number"), info["source_timestamp"])
            if lost:
                self.get_logger().warning(f"{lost} message(s) of {topic} lost before the recorder took them (it fell "
                                          f"behind); so far: {self.gaps.describe()}", throttle_duration_sec=1.0)
        return write

    def flush(self) -> None:
        try:
            self.writer.flush_if_due()
        except OSError as err:
            raise RecordingFailed(err) from err

    def drain(self) -> None:
        """Take what the subscriptions still hold (at shutdown), for at most :data:`DRAIN_SECONDS`."""
        deadline, idle = time.monotonic() + DRAIN_SECONDS, 0
        while idle < 3 and time.monotonic() < deadline:
            count = self.writer.message_count
            rclpy.spin_once(self, timeout_sec=0.05)
            idle = idle + 1 if self.writer.message_count == count else 0

    def close(self, failure: RecordingFailed | None = None) -> int:
        """Finish the bag (its gaps record, then the summary) and put it in place; the exit status.
        After a ``failure``, or when finishing fails too, close what can be closed and leave the
        ``.partial`` for ``activeclass bag recover``, said in one line."""
        if self.gaps.lost:
            self.get_logger().error(f"the recording has gaps: {self.gaps.describe()}")
        try:
            self.writer.add_metadata(GAPS_RECORD, gaps_record(self.gaps))
            self.writer.close()
        except OSError as err:
            failure = failure or RecordingFailed(err)
            self.writer.abandon()
        if failure is not None:
            cause = failure.__cause__ or failure.args[0]
            why = getattr(cause, "strerror", None) or str(cause)
            self.get_logger().error(f"recording failed: {why}; {self.writer.path} holds the {self.writer.message_count} "
                                    f"messages written before it (up to the last flush); recover them with "
                                    f"`activeclass bag recover {self.writer.path}`")
            return RECORDING_FAILED
        replace_output(self.writer.path, self.output)
        self.get_logger().info(f"wrote {self.writer.message_count} messages to {self.output}")
        return 0


def message_class(type_name: str):
    """``pkg/msg/Type`` -> the generated Python class (``pkg.msg.Type``)."""
    package, _, name = type_name.split("/")
    module = __import__(f"{package}.msg", fromlist=[name])
    return getattr(module, name)


def _stop(signum, frame) -> None:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> int:
    """``recorder --ros-args -p output:=run.mcap -p scenario:=intruder ...``."""
    args = parse_node_arguments(NODE_NAME, __doc__.strip().splitlines()[0], RECORDER_SPECS, args)
    os.nice(NICENESS)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # SIGINT and SIGTERM finish the bag; the flush timer wakes the executor, so the handler runs
    # within flush_interval.  rclpy's own handlers would shut the context down (nothing left could
    # be taken) or end the process unflushed.
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    node, failure, status = None, None, 0
    try:
        node = RecorderNode()
        rclpy.spin(node)
    except KeyboardInterrupt:
        if node is not None:
            node.drain()
    except ExternalShutdownException:
        pass
    except RecordingFailed as err:
        failure = err
    except (ParameterError, OSError) as err:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(err))
        return 2
    finally:
        if node is not None:
            status = node.close(failure)
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
