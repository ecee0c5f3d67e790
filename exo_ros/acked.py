"""Wait until the readers acknowledged what a set of publishers sent (one bounded helper).

A DDS writer that goes away takes the samples its reliable readers have not acknowledged
with it: a node that ends by itself (``plant_sim`` after ``duration``, the control host's
final flush, the synthetic traffic of :mod:`exo_ros.bag.traffic`) first waits here, so a
recorder that lags behind on a loaded machine still receives the last steps.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

__all__ = ["wait_all_acked"]


def wait_all_acked(publishers: Iterable[Any], timeout_s: float) -> bool:
    """Wait, at most ``timeout_s`` in all, until every matched reliable reader of each
    publisher acknowledged everything it published so far.

    Parameters
    ----------
    publishers : iterable of rclpy.publisher.Publisher
        A publisher without a matched subscription is skipped (nothing to wait for); a best
        effort one returns at once (no acknowledgements).
    timeout_s : float
        The bound for all of them together, s (each waits for what is left of it; once it
        is spent, the rest are only checked).

    Returns
    -------
    bool
        True if every publisher's samples were acknowledged in time.

    Raises
    ------
    rclpy exceptions
        As ``Publisher.wait_for_all_acked`` (e.g. the context was shut down by a signal);
        the caller decides whether that matters.
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    ok = True
    for pub in publishers:
        if pub.get_subscription_count() == 0:
            continue
        left = max(0.0, deadline - time.monotonic())
        ok = pub.wait_for_all_acked(Duration(seconds=left)) and ok
    return ok
