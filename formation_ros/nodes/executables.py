"""Console entry points of the node executables (``ros2 run formation_ros <exe>``).

Kept free of heavy imports, so that a Ctrl-C or SIGTERM arriving while rclpy is still
being imported ends the process quietly (exit code 0) instead of with a traceback.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys

__all__ = ["agent", "simulator", "recorder", "replay", "relay"]


_interrupted = []


def _on_signal(signum, frame):
    # Nothing exists yet to clean up, and an exception raised here may land inside one of
    # importlib's callbacks, where Python can only print it ("Exception ignored in ...",
    # with a traceback): leave at once, quietly.
    _interrupted.append(signum)
    sys.stderr.flush()
    os._exit(0)


def _run(module: str) -> int:
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        main = importlib.import_module(f"formation_ros.nodes.{module}").main
    except BaseException:
        if _interrupted:  # stopped while starting: nothing to clean up
            return 0
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return main()


def agent() -> int:
    return _run("agent")


def simulator() -> int:
    return _run("simulator")


def recorder() -> int:
    return _run("recorder")


def replay() -> int:
    return _run("replay")


def relay() -> int:
    return _run("relay")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(globals()[sys.argv.pop(1)]())
