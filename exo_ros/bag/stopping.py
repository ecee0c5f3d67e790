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

So the bag is complete at most :data:`FINISH_S` after SIGINT plus the time to write what is
still queued, and the process is gone :data:`TEARDOWN_S` later. Writing the queue is ms at
the graph's rates on an idle machine; on a loaded one, with a bag that splits every few
hundred steps (each split writes a summary and fsyncs ``metadata.yaml``), it took up to
2.7 s more: ``bench/stress_recorder_stop.py``, 451 clean cycles at load average 9-16 on 2
CPUs, signal to process gone: median 0.9-1.1 s, p99 3.9-4.7 s, max 4.7 s (18 cycles above
the 3 s of :data:`EXIT_BOUND_S`, 15 of them ``split``); 120 cycles at load average 1-3:
median 0.52 s, p99 2.16 s, max 2.57 s. The launcher therefore gives the
recorder :data:`LAUNCHER_SIGINT_S` before it sends SIGTERM (which finishes the file at
once).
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
#: What the launcher waits after SIGINT before it SIGTERMs the recorder, s: the bound plus
#: a margin for writing the queue on a loaded machine (measured above: at most 4.7 s).
LAUNCHER_SIGINT_S = EXIT_BOUND_S + 5.0
