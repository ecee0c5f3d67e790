"""A controller's ``/exo/estop`` request that is not dropped when the server is not up.

A node that faults on its own (a PID's tracking monitor) goes to its safe state at once
(zero output) and asks the supervisor for the graph-wide e-stop (``std_srvs/Trigger`` on
``/exo/estop``). If the service is not ready (the plant or supervisor starts late, has
restarted, or is gone), a request that is only tried once is lost, and the rest of the
graph never stops. :class:`EstopRequest` keeps it until it is settled:

- the first attempt is made at once (:meth:`EstopRequest.request`: a readiness check and
  ``call_async``, never a wait: the control callback goes on);
- while the service is not ready, it is tried again from a timer of the node's executor,
  :data:`RETRY_MIN_S` after the first attempt, the interval doubling up to
  :data:`RETRY_MAX_S` (bounded: one readiness check per attempt, at most one call in
  flight); a call without a response for :data:`CALL_TIMEOUT_S` is sent again;
- the retries stop once a call is answered (served), or once the node sees ``ESTOP`` on
  ``/exo/safety_state`` (the supervisor is stopped, whoever asked);
- until the node sees ``ESTOP`` there, it must not follow a ``RUNNING`` or ``RAMP_IN`` it
  observes (:meth:`EstopRequest.holds`): such a state was published before the supervisor
  knew of the request (e.g. a late plant's first, transient-local ``RUNNING``), and
  following it would take the controller out of its safe state with its fault unhandled.
  A reset is therefore only followed after the supervisor's ``ESTOP`` was seen;
- logged: the first failed attempt (ERROR), then every :data:`LOG_EVERY_S` while it is still
  not served (WARN), the attempt that was served and its answer (INFO / WARN if refused).
"""

from __future__ import annotations

import time
from typing import Any

from std_srvs.srv import Trigger

from exo_msgs_py import topics
from exo_sim.safety import SafetyState

#: s from the first attempt to the first retry; the interval then doubles.
RETRY_MIN_S = 0.05
#: Longest interval between two attempts, s.
RETRY_MAX_S = 1.0
#: A call not answered within this long is sent again, s.
CALL_TIMEOUT_S = 1.0
#: While not served, a WARN at most this often, s.
LOG_EVERY_S = 5.0


class EstopRequest:
    """The ``/exo/estop`` client of one node, with its retries (see the module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the client and the retry timer (its executor runs them).
    clock : rclpy.clock.Clock, optional
        Clock of the retry timer (default the node's; a node on sim time should pass a
        steady clock: the retries must go on when ``/clock`` stops).
    """

    def __init__(self, node: Any, clock: Any = None) -> None:
        self.node = node
        self.client = node.create_client(Trigger, topics.ESTOP)
        self.timer = node.create_timer(RETRY_MIN_S, self._retry, clock=clock, autostart=False)
        #: a request was made and the node has not seen ESTOP on /exo/safety_state since
        self.pending = False
        #: a call was answered since the last request
        self.served = False
        self.attempts = 0  # calls sent for the current request
        self.checks = 0  # readiness checks (attempts) for the current request
        self.why = ""
        self._future: Any = None
        self._sent_at = 0.0
        self._first_at = 0.0
        self._next_at = 0.0
        self._interval = RETRY_MIN_S
        self._logged_at = 0.0

    # -- the node's side ------------------------------------------------------------------
    def request(self, why: str) -> None:
        """Ask for the e-stop (the caller is already in its safe state); never blocks."""
        self.why = why
        if self.pending and not self.served:  # already being retried: one request in flight
            return
        now = time.monotonic()
        self.pending, self.served = True, False
        self.attempts = self.checks = 0
        self._future = None
        self._first_at = now
        self._interval = RETRY_MIN_S
        self._logged_at = 0.0
        self._attempt(now)
        self.timer.reset()  # retries (and a call's answer timeout) from the executor

    def holds(self, observed: SafetyState) -> bool:
        """The node observed ``observed`` on ``/exo/safety_state``: True if it must not
        follow it (a request is pending and this is not yet the supervisor's ESTOP)."""
        if not self.pending:
            return False
        if observed is SafetyState.ESTOP:
            self.pending = False
            self._stop()
            return False
        return True

    def status(self) -> str:
        """For the diagnostics: ``none``, ``served``, or ``pending: ...``."""
        if not self.pending:
            return "served" if self.served else "none"
        if self.served:
            return "served, waiting for ESTOP on /exo/safety_state"
        return (f"pending: not served after {time.monotonic() - self._first_at:.1f} s "
                f"({self.checks} attempts, {self.attempts} calls)")

    # -- retries --------------------------------------------------------------------------
    def _attempt(self, now: float) -> None:
        self.checks += 1
        if self._future is not None:
            if not self._future.done() and now - self._sent_at < CALL_TIMEOUT_S:
                return  # a call in flight: wait for its answer
            self._future = None  # no answer in time: send it again
        if self.client.service_is_ready():
            self.attempts += 1
            self._sent_at = now
            self._future = self.client.call_async(Trigger.Request())
            self._future.add_done_callback(self._on_response)
            return
        log = self.node.get_logger()
        if self.checks == 1:
            log.error(f"{topics.ESTOP} unavailable; holding zero output and retrying until it "
                      f"is served or ESTOP is seen on {topics.SAFETY_STATE} ({self.why})")
            self._logged_at = now
        elif now - self._logged_at >= LOG_EVERY_S:
            log.warning(f"{topics.ESTOP} still not served after {now - self._first_at:.1f} s "
                        f"({self.checks} attempts); output held at zero")
            self._logged_at = now

    def _retry(self) -> None:
        if not self.pending or self.served:
            self._stop()
            return
        now = time.monotonic()
        if now < self._next_at:
            return
        self._attempt(now)
        self._interval = min(2.0 * self._interval, RETRY_MAX_S)
        self._next_at = now + self._interval

    def _on_response(self, future: Any) -> None:
        if future is not self._future:
            return  # an older call answered late: the newer one counts
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 - a failed call is retried
            self.node.get_logger().warning(f"{topics.ESTOP} call failed: {exc!r}; retrying")
            self._future = None
            return
        self.served = True
        self._stop()
        waited = time.monotonic() - self._first_at
        text = (f"{topics.ESTOP} served after {waited:.3f} s ({self.attempts} call(s)): "
                f"success={response.success}, {response.message!r}")
        if response.success:
            self.node.get_logger().info(text)
        else:
            self.node.get_logger().warning(text)

    def _stop(self) -> None:
        self.timer.cancel()
        self._next_at = 0.0
