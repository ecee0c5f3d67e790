"""The rclpy nodes of the graph, each its own executable (``main(args=None)``).

- :mod:`exo_ros.nodes.plant_sim`: plant simulator (lockstep or real time).
- :mod:`exo_ros.nodes.pid_controller`: one joint's PID, one process per joint.
- :mod:`exo_ros.nodes.trajectory`: reference generator (gait or shoulder exercise).
- :mod:`exo_ros.nodes.common`: start-up, parameters, diagnostics, guarded callbacks.

The message contract is in :mod:`exo_msgs_py` (``exo_msgs_py/README.md``).
"""

import os as _os
import signal as _signal
import sys as _sys
import time as _time

#: The node executables (console scripts and ``ros/lib/exo_ros/<name>``).
NODE_EXECUTABLES = frozenset(
    {"plant_sim", "pid_controller", "trajectory", "tuner", "recorder", "control_host"}
)


#: ``signal`` = the stop signal received (None: none yet); ``spinning``: the node runs, a
#: signal only ends the spin (rclpy's own handler shuts the context down), nothing raises.
#: ``before_exit``: callables run (best effort, in order) before a forced exit, to leave the
#: node's state safe (e.g. a trace or bag closed); ``forced``: set when the exit was forced.
STOP: dict = {"signal": None, "spinning": False, "before_exit": [], "forced": None}

#: Default of ``EXO_STOP_DEADLINE_S``: a node still running this long (s) after its first stop
#: signal is ended with ``os._exit`` (the stop is bounded even if ``destroy_node``, rclpy's
#: shutdown or the interpreter's exit stalls). A second SIGINT/SIGTERM forces the exit at once.
DEFAULT_STOP_DEADLINE_S = 10.0


def stop_deadline_s() -> float:
    """The stop deadline (s): ``EXO_STOP_DEADLINE_S`` if a positive number, else the default."""
    try:
        value = float(_os.environ.get("EXO_STOP_DEADLINE_S", DEFAULT_STOP_DEADLINE_S))
    except ValueError:
        return DEFAULT_STOP_DEADLINE_S
    return value if value > 0.0 else DEFAULT_STOP_DEADLINE_S


def force_exit(why: str, code: int) -> None:
    """Run the ``STOP["before_exit"]`` hooks, say why on stderr, then ``os._exit(code)``.

    Called from the stop watcher thread; never returns.
    """
    STOP["forced"] = why
    for hook in list(STOP["before_exit"]):
        try:
            hook()
        except Exception:  # noqa: BLE001 - exiting anyway; the next hook may still help
            pass
    prog = _os.path.basename(_sys.argv[0]) if _sys.argv else "node"
    try:
        _os.write(2, f"[{prog}] {why}: forced exit ({code})\n".encode())
    except OSError:
        pass
    _os._exit(code)


def _watch_stop_signals(fd: int) -> None:
    """Stop watcher thread: the wakeup fd of the C-level signal handler, read off the main
    thread, so a stall of the main thread in C (no Python handler can run there) still ends.

    After the first stop signal of a running node (``STOP["spinning"]``, set by
    ``run_node`` and the tuner), a second one, or the stop deadline, forces the exit
    (:func:`force_exit`). Signals to a process that does not spin that way are ignored here.
    """
    import select

    stops = {int(_signal.SIGINT), int(_signal.SIGTERM)}
    first_at, first_sig = None, int(_signal.SIGTERM)
    while True:
        timeout = None
        if first_at is not None:
            timeout = max(0.0, first_at + stop_deadline_s() - _time.monotonic())
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:  # the deadline passed
            name = _signal.Signals(first_sig).name
            force_exit(f"still stopping {stop_deadline_s():g} s after {name}", 128 + first_sig)
        try:
            data = _os.read(fd, 64)
        except BlockingIOError:
            continue
        except OSError:
            return
        for signum in data:
            if signum not in stops or not STOP["spinning"]:
                # start-up: _on_stop_signal leaves at once; a process that never spins
                # through run_node (the recorder has its own handlers): not ours to end
                continue
            if first_at is None:
                first_at, first_sig = _time.monotonic(), signum
            else:
                force_exit(f"second stop signal ({_signal.Signals(signum).name})",
                           128 + signum)


def _start_stop_watcher() -> bool:
    """Route the C-level signal wakeups to :func:`_watch_stop_signals` (main thread only)."""
    import threading

    if STOP.get("watcher") is not None:
        return True
    r, w = _os.pipe()
    _os.set_blocking(r, False)
    _os.set_blocking(w, False)
    try:
        _signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread
        _os.close(r)
        _os.close(w)
        return False
    t = threading.Thread(target=_watch_stop_signals, args=(r,), name="exo-stop-watcher",
                         daemon=True)
    t.start()
    STOP["watcher"] = t
    return True


def _on_stop_signal(signum: int, _frame) -> None:
    first = STOP["signal"] is None
    STOP["signal"] = signum
    if STOP["spinning"]:
        return  # no KeyboardInterrupt inside a callback: the executor sees the shutdown
    # start-up (imports, numba compiling, the node's construction): nothing to save yet,
    # and an exception raised here could land inside numba/llvmlite callbacks (which only
    # print it): leave at once, exit 0
    if first:
        prog = _os.path.basename(_sys.argv[0]) if _sys.argv else "node"
        try:  # os.write, not print: a signal handler takes no lock (print's buffer has one)
            _os.write(2, f"[{prog}] {_signal.Signals(signum).name} during start-up: "
                         "stopping\n".encode())
        except Exception:  # noqa: BLE001 - exiting anyway
            pass
    _os._exit(0)


def install_stop_handlers() -> bool:
    """Handle SIGINT/SIGTERM with :func:`_on_stop_signal` (main thread only).

    Must run before ``rclpy.init``: rclpy's handler chains to the Python one it finds.
    Also starts the stop watcher (:func:`_watch_stop_signals`): once the node runs, a second
    stop signal or the stop deadline (:func:`stop_deadline_s`) forces the exit.
    """
    try:
        for s in (_signal.SIGINT, _signal.SIGTERM):
            _signal.signal(s, _on_stop_signal)
    except ValueError:  # not the main thread
        return False
    return _start_stop_watcher()


def stop_signal_name() -> str | None:
    """``'SIGINT'``/``'SIGTERM'`` once one was received, else None."""
    s = STOP["signal"]
    return None if s is None else _signal.Signals(s).name


def is_node_process() -> bool:
    """True when this process runs a node executable (or ``python -m exo_ros.nodes.X``)."""
    if not _sys.argv:
        return False
    name = _os.path.basename(_sys.argv[0])
    if name == "-m":  # python -m exo_ros.nodes.X, while runpy imports the parent packages
        orig = list(getattr(_sys, "orig_argv", ()))
        if "-m" in orig[:-1]:
            name = orig[orig.index("-m") + 1].rsplit(".", 1)[-1]
    return name.removesuffix(".py") in NODE_EXECUTABLES


# a node process: a Ctrl-C while it still imports (rclpy, numba: seconds) ends it cleanly
if is_node_process():
    install_stop_handlers()
