"""Start-up and clean shutdown shared by the two nodes: signals, executor, exit codes.

SIGINT and SIGTERM both end the spin; the node's ``before_exit()`` stops a plan in progress, the
executor and node are destroyed, ``rclpy.try_shutdown()`` runs and the process exits 0 without a
traceback. Invalid parameters (or a model file that cannot be loaded) at start-up exit 2 with
one line naming the problem.
"""
from __future__ import annotations

import signal
import sys

from rclpy.lifecycle import TransitionCallbackReturn
import rclpy
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions


class StartupError(RuntimeError):
    """A configuration problem found while starting a node (shown as one line, exit 2)."""


# What to install for a module a node cannot import (one line at start-up, exit 2).
INSTALL_HINTS = {
    "ompl": "the OMPL Python bindings: pip install ompl==1.7.0",
    "torch": "torch: pip install torch==2.13.0 (the CPU build), or set normaliser to geodesic",
    "numba": "numba: pip install numba==0.68.1",
}


def start_lifecycle(node, autostart: bool) -> None:
    """``autostart``: configure and activate now, as nav2_lifecycle_manager would (a failed
    configure is a StartupError: one line, exit 2); else wait in unconfigured for a manager."""
    if not autostart:
        node.get_logger().info("unconfigured: waiting for lifecycle transitions "
                               "(autostart_node is false)")
        return
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        raise StartupError(f"configure failed: {node.configure_error}")
    node.trigger_activate()


def destroy_all(entities) -> list:
    """Destroy what configure made, as (destroy function, entity) pairs; returns []."""
    for destroy, entity in entities:
        try:
            destroy(entity)
        except Exception:  # noqa: BLE001 - already gone
            pass
    return []


def missing_dependency(exc: ImportError, prog: str) -> str:
    name = (exc.name or "").split(".")[0]
    hint = INSTALL_HINTS.get(name, f"{name or exc}: install it (see the README's install)")
    return f"{prog}: error: a required module is missing: {hint}"


def run(node_cls, args=None, *, num_threads: int = 1, prog: str = "") -> int:

    prog = prog or node_cls.__name__
    received = []

    def _on_signal(signum, frame):  # only note it: the spin loop below looks every 0.1 s
        received.append(signum)

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    # Our own handlers, not rclpy's: the context must stay valid while a plan in progress is
    # stopped and its (shortened) answer is sent.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    try:
        try:
            node = node_cls()
        except (StartupError, ParameterException, InvalidParameterValueException,
                ValueError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
            return 2
        except ImportError as exc:
            print(missing_dependency(exc, prog), file=sys.stderr, flush=True)
            return 2
        executor = (MultiThreadedExecutor(num_threads=num_threads) if num_threads > 1
                    else SingleThreadedExecutor())
        executor.add_node(node)
        while not received and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, _on_signal)  # a second signal must not interrupt cleanup
        if node is not None:
            try:
                node.before_exit()
            except Exception as exc:  # noqa: BLE001 - shutting down regardless
                print(f"{prog}: while stopping: {exc}", file=sys.stderr, flush=True)
        if executor is not None:
            try:
                executor.shutdown(timeout_sec=5.0)
            except Exception:  # noqa: BLE001
                pass
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return 0
