"""Managed (lifecycle) nodes: :class:`ManagedNode` is a :class:`~mce_irl_ros.ros.runtime.NodeBase`
with rclpy's lifecycle state machine and its services (``ros2 lifecycle get/set /<node>``),
as nav2's nodes are.

A subclass implements :meth:`ManagedNode.configure` (load and check what it needs, create its
topics with :meth:`~ManagedNode.managed_publisher` / :meth:`~ManagedNode.managed_subscription`;
raise :class:`ConfigError` or ``ValueError`` to refuse), :meth:`~ManagedNode.activate`,
:meth:`~ManagedNode.deactivate` and :meth:`~ManagedNode.released`.  A refused configure
leaves the node *unconfigured* with the reason (``lc_error``: logged, in /diagnostics as
ERROR); *cleanup* and *shutdown* destroy the managed topics; *shutdown* also ends the process
(:meth:`~mce_irl_ros.ros.runtime.NodeBase.request_exit`).  :meth:`~ManagedNode.start` with
``autostart`` configures and activates at once (an unmanaged node's behaviour; a refusal
raises :class:`ConfigError`: exit 2 from :func:`~mce_irl_ros.ros.runtime.run`).

rclpy's lifecycle transition callback ``on_shutdown(state)`` shares its name with
``NodeBase.on_shutdown(reason)`` (the process's end): :meth:`ManagedNode.on_shutdown` tells
the two apart by the argument's type.
"""
from __future__ import annotations

import traceback
from typing import Any

from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from mce_irl_ros.ros import diagnostics as diag
from mce_irl_ros.ros.params import ConfigError
from mce_irl_ros.ros.runtime import NodeBase

__all__ = ["ManagedNode", "OK", "FAIL"]

OK, FAIL = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNodeMixin, NodeBase):
    """NodeBase + the lifecycle state machine (``lc_state``: unconfigured, inactive, active,
    finalized; ``lc_error``: why the last configure was refused)."""

    def __init__(self, node_name: str, **kwargs: Any):
        NodeBase.__init__(self, node_name, **kwargs)
        self.lc_state, self.lc_error = "unconfigured", ""
        self._managed: list[Any] = []
        self._autostarting, self._unexpected = False, None
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)

    def start(self, autostart: bool) -> None:
        """With ``autostart``: configure and activate now, or raise ConfigError (its one line
        is the start-up error; nothing else is logged)."""
        self._autostarting = autostart
        try:
            if autostart and (self.trigger_configure() != OK or self.trigger_activate() != OK):
                if self._unexpected is not None:   # a bug, not a refusal: exit 1, traceback
                    raise self._unexpected
                raise ConfigError(self.lc_error or f"{self.get_name()} did not activate")
        finally:
            self._autostarting = False

    # ---- what a subclass implements
    def configure(self) -> None:
        """Load and check, create the managed topics; raise ConfigError / ValueError to refuse."""

    def activate(self) -> None:
        """Start working (the node is active once this returns)."""

    def deactivate(self) -> None:
        """Stop working at once (the node is inactive already)."""

    def released(self) -> None:
        """The managed topics are destroyed: drop what configure made."""

    # ---- managed entities
    def managed_publisher(self, *args: Any, **kwargs: Any) -> Any:
        pub = self.create_publisher(*args, **kwargs)
        self._managed.append(pub)
        return pub

    def managed_subscription(self, *args: Any, **kwargs: Any) -> Any:
        sub = self.create_subscription(*args, **kwargs)
        self._managed.append(sub)
        return sub

    def release(self) -> None:
        for e in reversed(self._managed):
            (self.destroy_publisher if hasattr(e, "publish") else self.destroy_subscription)(e)
        self._managed.clear()
        self.released()

    # ---- rclpy lifecycle callbacks
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure()
        except (ConfigError, ValueError) as exc:
            self.release()
            self.lc_error = " ".join(str(exc).split())
            if not self._autostarting:
                self.get_logger().error(f"configure refused, staying unconfigured: "
                                        f"{self.lc_error}")
            return FAIL
        except Exception as exc:  # rclpy would swallow it: keep it, log it, ERROR transition
            self.release()
            self._unexpected, self.lc_error = exc, f"{type(exc).__name__}: {exc}"
            if not self._autostarting:
                self.get_logger().error(f"configure raised:\n{traceback.format_exc()}")
            return TransitionCallbackReturn.ERROR
        self.lc_state, self.lc_error = "inactive", ""
        return OK

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.lc_state = "active"
        self.activate()
        return OK

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.lc_state = "inactive"
        self.deactivate()
        return OK

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        self.lc_state = "unconfigured"
        return OK

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        self.lc_state = "unconfigured"
        return OK

    def on_shutdown(self, arg: Any) -> Any:  # type: ignore[override]
        if not isinstance(arg, LifecycleState):   # NodeBase.on_shutdown(reason): process end
            return NodeBase.on_shutdown(self, arg)
        if self.lc_state == "active":
            self.lc_state = "inactive"
            self.deactivate()
        self.release()
        self.lc_state = "finalized"
        self.request_exit(0, "lifecycle shutdown")
        return OK

    def diagnostic_level(self) -> tuple[int, str] | None:
        return (diag.ERROR, f"unconfigured: {self.lc_error}") if self.lc_error else None
