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
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .params import ParameterError, Spec

#: The parameters every managed node has.
LIFECYCLE_SPECS = (
    Spec("autostart", True, "configure and activate at start; false: wait in unconfigured for lifecycle "
         "transitions (ros2 lifecycle set NODE configure, activate)"),
)


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions call the subclass's ``configure``, ``activate``,
    ``deactivate`` and ``cleanup`` (see the module docstring)."""

    configure_error: ParameterError | None = None
    autostarting = False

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
        """Configure and activate now; :class:`ParameterError` when configure fails."""
        self.autostarting = True
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error or ParameterError("configure failed")
            self.trigger_activate()
        finally:
            self.autostarting = False
