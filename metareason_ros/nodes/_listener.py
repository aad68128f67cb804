"""A subscription served by a thread of its own, with as little Python as possible per message.

Why: a decision should reach the planner's StopHandle with as little Python in between as
possible. (This mattered most while planning ran in the node's own process, where OMPL's
``solve()`` held the GIL except between Python callbacks; planning now runs in a worker process,
and the node's remaining threads still share one GIL.) An
executor's spin cycle (wait-set rebuild, task hand-off to a worker thread) runs thousands of
bytecodes per message; this loop waits in C (GIL released) and runs a few dozen, so a stop
decision reaches the planner's StopHandle within a few GIL hand-offs.

It uses rclpy's wait set directly (the same ``_rclpy`` binding the executors use). The
subscription belongs to a hidden helper node (name starts with ``_``) that is in no executor, so
nothing else takes its messages. If the binding is not as expected, :func:`make_listener`
returns None and the caller uses an ordinary executor subscription instead.
"""
from __future__ import annotations

import threading

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node


class Listener:
    def __init__(self, node, msg_type, topic: str, qos, callback):
        self._rclpy = _rclpy
        self._callback = callback
        self._sub = node.create_subscription(msg_type, topic, lambda m: None, qos)
        self._node = node
        self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f"listener:{topic}",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sub, ws = self._sub, self._ws
        handle, msg_type, callback = sub.handle, sub.msg_type, self._callback
        try:
            while self._running:
                with handle:
                    ws.clear_entities()
                    ws.add_subscription(handle)
                    ws.wait(100_000_000)  # 0.1 s, GIL released; then look at _running
                    while True:
                        taken = handle.take_message(msg_type, False)
                        if taken is None:
                            break
                        callback(taken[0])
        except Exception:  # noqa: BLE001 - destroyed during shutdown
            if self._running:
                raise

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5.0)  # a loaded machine can be slow to hand the GIL over


def make_listener(main_node, msg_type, topic: str, qos, callback):
    """(Listener, helper node) for ``topic`` as ``main_node`` resolves it (namespace and
    remapping included), or (None, None) if this rclpy cannot provide one."""
    try:
        resolved = main_node.resolve_topic_name(topic)
        helper = Node(f"_{main_node.get_name()}_listener", context=main_node.context,
                      use_global_arguments=False, start_parameter_services=False,
                      enable_rosout=False)
        return Listener(helper, msg_type, resolved, qos, callback), helper
    except (AttributeError, TypeError, ImportError):
        return None, None
