"""Process plumbing shared by the node executables and the runner: init, executor, spin,
clean shutdown.

The executor is a choice: ``events`` (``rclpy.experimental.EventsExecutor``, the
default: the fastest here and it passes every test) or ``single``
(``SingleThreadedExecutor``); set ``FORMATION_ROS_EXECUTOR`` or pass ``kind``.  Both are
driven by ``spin_once`` loops, since ``EventsExecutor.spin()`` never returns here.
"""
from __future__ import annotations

import inspect
import os
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from ..core.schema import ScenarioError

__all__ = ["EXECUTORS", "make_executor", "spin_until", "run_node", "wait_delivered", "quiet_at_shutdown",
           "with_message_info"]

EXECUTORS = ("events", "single")


def quiet_at_shutdown(callback):
    """For a node method used as a callback that publishes: when the node's context is
    being shut down (SIGINT/SIGTERM arrived between two events), a failure to publish is
    dropped instead of ending the process with a ``[FATAL] Exception in callback`` dump;
    any other failure still raises."""
    import functools

    @functools.wraps(callback)
    def wrapper(self, *args):
        try:
            return callback(self, *args)
        except Exception:
            node = self if hasattr(self, "context") else self.node  # a node, or a node's driver
            if node.context.ok():
                raise

    return wrapper


def make_executor(kind: str | None = None, context=None):
    """A new executor of ``kind`` (``events`` or ``single``; default from the environment)."""
    kind = kind or os.environ.get("FORMATION_ROS_EXECUTOR", "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ScenarioError("executor", f"must be one of {', '.join(EXECUTORS)} (got {kind!r})")


class with_message_info:
    """A subscription callback ``fn(msg, info)`` that gets the message's ``MessageInfo``
    (``info["source_timestamp"]``, ``info["received_timestamp"]``: ns) with either executor.

    rclpy passes the info to a callback that takes two arguments; rclpy 7.1.6's
    ``EventsExecutor`` then calls it with one argument, the ``(msg, info)`` pair, where the
    other executors call it with two.  This callable looks like ``(msg, info)`` to rclpy's
    signature check and takes both forms."""

    __signature__ = inspect.Signature([inspect.Parameter(n, inspect.Parameter.POSITIONAL_ONLY)
                                       for n in ("msg", "info")])

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, *args):
        if len(args) == 1:  # EventsExecutor: one (msg, info) tuple
            args = args[0]
        return self.fn(*args)


def spin_until(executor, done: Callable[[], bool], context=None, timeout: float | None = None,
               step: float = 0.05) -> bool:
    """``spin_once`` until ``done()`` or the context shuts down or ``timeout`` (s, wall)
    passes; returns ``done()``."""
    import math
    import time

    deadline = math.inf if timeout is None else time.monotonic() + timeout
    ok = context.ok if context is not None else rclpy.ok
    spin_once = executor.spin_once
    i = 0
    while not done():
        if i % 16 == 0 and (not ok() or time.monotonic() > deadline):  # every event is one call:
            break  # check the context and the clock every 16 events only
        spin_once(timeout_sec=step)
        i += 1
    return done()


def wait_delivered(publishers, timeout: float = 3.0) -> bool:
    """Wait (at most ``timeout`` s in all) until every subscriber acknowledged every
    message of ``publishers``, so that a process exiting right after its last message
    loses nothing."""
    import time

    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    return all(p.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
               for p in publishers)


def run_node(cls, args=None, until: Callable | None = None, body: Callable | None = None,
             on_exit: Callable | None = None, on_stop: Callable | None = None, prog: str | None = None) -> int:
    """Run one node class as a process: exit code 0 on Ctrl-C/SIGTERM or when
    ``until(node)`` holds, 2 with one line on a bad argument or parameter (a bad
    ``--ros-args`` rule, an unknown ROS argument, a ``-p`` rule rcl would ignore, a value
    the validator refuses).  ``body(node)``, when given, replaces the spin loop (the
    replay publishes on its own schedule); ``on_exit(node)`` runs once the loop ended by
    ``until`` (e.g. to wait for delivery) and may return the exit code.

    ``on_stop(node)``, when given, runs however the node ends once built (a signal, an
    error raised in a callback, ``until``) while the context is still valid, so that it
    can still publish (the agent's zero command): SIGINT and SIGTERM then only ask the
    spin loop to end, instead of shutting the context down under it as rclpy's own
    handlers do.  ``prog`` names the program in error lines (default: the executable's
    name without the ``formation-ros-`` prefix pip installs it with).

    A callback that fails while a signal is shutting the process down (a timer publishing
    on a context that is going away) ends it quietly, like the signal itself.  With
    ``FORMATION_ROS_STATS`` set to a directory, the node's ``counters()`` are written
    there as JSON at exit (``formation-ros run --processes`` collects them)."""
    import re
    import signal
    import warnings

    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.logging import LoggingSeverity, set_logger_level
    from rclpy.signals import SignalHandlerOptions

    from .params import check_parameter_rules

    RCLError = _rclpy.RCLError

    argv = sys.argv if args is None else args
    prog = prog or (os.path.basename(argv[0]) if argv else "").removeprefix("formation-ros-") or cls.__name__
    stop = []
    init_options = {}
    if on_stop is not None:
        def on_signal(signum, frame):
            stop.append(signum)

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        init_options["signal_handler_options"] = SignalHandlerOptions.NO
    set_logger_level("rcl", LoggingSeverity.FATAL)  # its "[ERROR] Failed to parse": our line says it
    try:
        rclpy.init(args=argv, **init_options)
    except RCLError as err:  # a bad --ros-args, e.g. a params file that does not parse
        reason = re.sub(r", at /\S+:\d+", "", str(err)).replace("failed to initialize rcl: ", "")
        print(f"{prog}: error: --ros-args: {reason}", file=sys.stderr)
        return 2
    except _rclpy.UnknownROSArgsError as err:  # --ros-args --bogus
        unknown = " ".join(re.findall(r"'([^']*)'", str(err))) or str(err)
        print(f"{prog}: error: --ros-args: unknown ROS argument(s): {unknown}", file=sys.stderr)
        return 2
    finally:
        set_logger_level("rcl", LoggingSeverity.UNSET)
    node = None
    code = 0
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                node = cls()
            except ScenarioError:
                raise
            except _rclpy.UnknownROSArgsError as err:  # node-level arguments (cli_args)
                unknown = " ".join(re.findall(r"'([^']*)'", str(err))) or str(err)
                raise ScenarioError("--ros-args", f"unknown ROS argument(s): {unknown}") from None
            except Exception:
                if not rclpy.ok():  # a signal arrived while the node was being built
                    return 0
                raise
        for w in caught:  # again, through the filters (PYTHONWARNINGS) this time
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        check_parameter_rules(node, argv)
        if body is not None:
            body(node)
        else:
            executor = make_executor()
            executor.add_node(node)
            done = (lambda: until(node)) if until else (lambda: False)
            if spin_until(executor, lambda: bool(stop) or done()) and not stop and on_exit:
                code = on_exit(node) or 0
    except ScenarioError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise  # a real failure, not the shutdown racing a callback
    finally:
        if node is not None:
            if on_stop is not None:
                try:
                    on_stop(node)
                except Exception as err:  # noqa: BLE001 - stopping must not hide why we stop
                    print(f"{prog}: warning: could not stop cleanly: {err}", file=sys.stderr)
            _write_counters(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _write_counters(node) -> None:
    """``node.counters()`` as JSON into ``$FORMATION_ROS_STATS/<fully qualified name>.json``."""
    import json

    folder = os.environ.get("FORMATION_ROS_STATS")
    counters = getattr(node, "counters", None)
    if not folder or counters is None:
        return
    name = node.get_fully_qualified_name().strip("/").replace("/", ".") or "node"
    try:
        with open(os.path.join(folder, f"{name}.json"), "w") as f:
            json.dump(counters(), f)
    except OSError:
        pass
