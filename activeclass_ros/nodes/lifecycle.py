"""Managed (lifecycle) nodes: the transitions of ``rclpy.lifecycle`` as Nav2's servers use them.

A :class:`ManagedNode` subclass implements ``configure`` (load the model, build what the node
needs, create its publishers inactive), ``activate`` (start the traffic: subscriptions,
timers), ``deactivate`` (stop it) and ``cleanup`` (release what configure built; it must be
safe to call in any state).  The lifecycle publishers are enabled and disabled by the base
class.  *shutdown* from any state and *error processing* clean up.  A configure that fails on a
bad parameter (:class:`~activeclass_ros.nodes.params.ParameterError`) leaves the node
unconfigured and says why.  With the ``autostart`` parameter (default true) the node configures
and activates itself at start, so ``classifier`` alone still just runs; with ``autostart:=false``
it waits in *unconfigured* for ``ros2 lifecycle set`` (``lifecycle_msgs/srv/ChangeState`` on
``~/change_state``) or a lifecycle manager.

One name, one node: *activate* refuses (stays inactive, logs why; with ``autostart`` the node
exits with status 2) while another node of the same fully qualified name is on the ROS graph,
since two classifiers of one name answer every report twice.  Discovery takes a moment, so
activation looks for :data:`DISCOVERY_GRACE` seconds after the node was created;
:meth:`ManagedNode.namesakes` is also what the diagnostics check while active.
"""

from __future__ import annotations

import time

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .params import ParameterError, Spec

#: The parameters every managed node has.
LIFECYCLE_SPECS = (
    Spec("autostart", True, "configure and activate at start; false: wait in unconfigured for lifecycle "
         "transitions (ros2 lifecycle set NODE configure, activate)"),
)


#: Seconds after a node's creation during which activation waits for discovery to show a namesake.
DISCOVERY_GRACE = 1.0
#: Seconds between two looks at the graph while waiting.
GRAPH_POLL = 0.05


class ActivationRefused(RuntimeError):
    """Activation refused: another node of this node's fully qualified name is on the graph."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions call the subclass's ``configure``, ``activate``,
    ``deactivate`` and ``cleanup`` (see the module docstring)."""

    configure_error: ParameterError | None = None
    activate_error: ActivationRefused | None = None
    autostarting = False

    def __init__(self, *args, **kwargs):
        self.created = time.monotonic()
        super().__init__(*args, **kwargs)

    def namesakes(self) -> int:
        """The other nodes on the graph with this node's namespace and name."""
        me = (self.get_name(), self.get_namespace())
        return max(0, sum((name, namespace) == me for name, namespace in self.get_node_names_and_namespaces()) - 1)

    def _namesake_error(self) -> ActivationRefused | None:
        """Why this node must not activate (a namesake on the graph), waiting out :data:`DISCOVERY_GRACE`."""
        while True:
            count = self.namesakes()
            if count or time.monotonic() > self.created + DISCOVERY_GRACE:
                break
            time.sleep(GRAPH_POLL)  # the graph is the middleware's: it fills without the executor
        if not count:
            return None
        return ActivationRefused(
            f"another node named {self.get_fully_qualified_name()} is on the ROS graph ({count} besides this one): "
            "refusing to activate, their messages would mix; give this one another name or namespace "
            "(--ros-args -r __node:=NAME or -r __ns:=/NS) or stop the other")

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure()
        except ParameterError as err:
            self.configure_error = err
            if not self.autostarting:  # autostart: the node's main() reports it and exits
                self.get_logger().error(f"configure failed: {err}")
            self.cleanup()
            return TransitionCallbackReturn.FAILURE
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.activate_error = self._namesake_error()
        if self.activate_error is not None:
            if not self.autostarting:  # autostart: the node's main() reports it and exits
                self.get_logger().error(str(self.activate_error))
            return TransitionCallbackReturn.FAILURE
        result = super().on_activate(state)  # enables the lifecycle publishers
        self.activate()
        self.get_logger().info("active")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.deactivate()
        self.get_logger().info("inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup()
        self.get_logger().info("cleaned up (unconfigured)")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup()
        self.get_logger().info("shut down (finalized)")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup()
        self.get_logger().error(f"error in state {state.label}: cleaned up (unconfigured)")
        return TransitionCallbackReturn.SUCCESS

    def autostart(self) -> None:
        """Configure and activate now; :class:`ParameterError` when configure fails,
        :class:`ActivationRefused` when activation does."""
        self.autostarting = True
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error or ParameterError("configure failed")
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise self.activate_error or ActivationRefused("activate failed")
        finally:
            self.autostarting = False
