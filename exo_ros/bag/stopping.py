"""How long the recorder takes to stop: the one statement of its stop budget (no ROS here).

After the first SIGINT (or ``max_duration_s``) the recorder

1. keeps taking what DDS still delivers until the topics have been quiet for
   :data:`QUIET_S`, for at most :data:`DRAIN_S` (a SIGTERM or a second signal ends this at
   once);
2. finishes the bag: drains its queue, writes the summary and ``metadata.yaml``. A guard
   thread finishes the bag itself if the main thread has not done so :data:`FINISH_S` after
   the first signal (e.g. stuck in rclpy or DDS);
3. tears down its subscriptions, executor and rclpy context, and exits 0. A guard thread
   ends the process (``os._exit``, the bag being finished) when the teardown takes longer
   than :data:`TEARDOWN_S`, or at once on any further signal.

So the bag is complete at most :data:`FINISH_S` after SIGINT, plus the time to write what
is still queued (ms for the graph's rates), and the process is gone at most
:data:`EXIT_BOUND_S` after it. The launcher gives the recorder :data:`LAUNCHER_SIGINT_S`
before it sends SIGTERM (which finishes the file at once).
"""

from __future__ import annotations

#: Quiet time that ends the final take, s.
QUIET_S = 0.3
#: Longest final take after the first signal, s.
DRAIN_S = 1.0
#: The bag is finished (summary, metadata.yaml) by this time after the first signal, s.
FINISH_S = 2.0
#: Longest teardown (subscriptions, executor, rclpy) once the bag is finished, s.
TEARDOWN_S = 1.0
#: The recorder process has exited by this time after the first signal, s.
EXIT_BOUND_S = FINISH_S + TEARDOWN_S
#: What the launcher waits after SIGINT before it SIGTERMs the recorder, s (a margin for
#: a loaded machine on top of :data:`EXIT_BOUND_S`).
LAUNCHER_SIGINT_S = EXIT_BOUND_S + 2.0
