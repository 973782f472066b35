"""What every ``r1-wbc`` node process shares: loading the robot, spinning one node until SIGINT or SIGTERM, and
taking the messages of busy topics without an executor (:func:`take_all`)."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from r1_wbc.robot.config import R1Config, load_config
from r1_wbc.robot.model import RobotModel

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.subscription import Subscription

SPIN_TIMEOUT = 0.1  # s: the longest a spin call blocks, so a stop request is seen within it


def not_spun(_msg: Any) -> None:
    """The callback of a subscription whose messages are taken (:func:`take_all`): never called, as no executor
    spins the node it is on."""


def take_all(subscription: Subscription) -> Iterator[tuple[Any, dict]]:
    """Every message waiting in ``subscription`` (on a node no executor spins), oldest first, each with the
    middleware's message info: ``received_timestamp`` and ``source_timestamp`` (ns, wall clock) and
    ``publication_sequence_number`` (the publisher's count). Serialized bytes for a raw subscription. This is the
    call rclpy's executors make for each message (``take_message``), without their wake-up and callback dispatch: a
    take costs a few microseconds (an empty one about 3), the executor some 100 a message."""
    while True:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if taken is None:
            return
        yield taken


def load_robot(urdf: Path, config: Path) -> tuple[RobotModel, R1Config]:
    """The robot model of ``urdf`` and the configuration of ``config`` validated against it."""
    model = RobotModel(urdf)
    return model, load_config(config, model)


def spin_node(node_factory: Callable[[], "Node"], duration: float | None = None, events_executor: bool = False) -> int:
    """Create a node with ``node_factory()``, spin it until SIGINT or SIGTERM (or for ``duration`` seconds), then
    stop it cleanly (its ``stop()`` first, if it has one).

    ``events_executor``: rclpy's ``EventsExecutor`` (Jazzy: ``rclpy.experimental``) instead of the default one; it
    costs a fraction of the CPU under high message rates, but (rclpy 7.1.6) takes no callbacks that ask for the
    message info. Either is driven by ``spin_once`` calls: the ``EventsExecutor``'s ``spin()`` delivered nothing and
    busy-looped when measured here. rclpy's own signal handlers are off: they would
    invalidate the context under a running callback. rclpy is imported here, not with the module, so that
    ``r1-wbc check`` can report a missing rclpy instead of failing to start."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    stop: list[bool] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = node_factory()
        executor = EventsExecutor() if events_executor else SingleThreadedExecutor()
        executor.add_node(node)
        end = time.monotonic() + duration if duration is not None else float("inf")
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        node.get_logger().info("shutting down")
    finally:
        if node is not None:
            if hasattr(node, "stop"):
                node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
