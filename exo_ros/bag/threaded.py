"""A writer thread in front of :class:`~exo_ros.bag.writer.BagWriter`.

ROS callbacks only append ``(topic_id, log_time, data, publish_time)`` to a deque (atomic
under the GIL, no lock); one thread drains it into the bag. Nothing is dropped: the queue
is unbounded, and :meth:`QueuedBagWriter.close` drains it before finishing the file.
"""

from __future__ import annotations

import threading
from collections import deque
from pathlib import Path

from exo_ros.bag.writer import BagWriter


class QueuedBagWriter:
    """Run a :class:`BagWriter` on its own thread.

    Parameters
    ----------
    writer : BagWriter
        The bag to write. After construction only this object may touch it.
    idle_wait : float
        How long the thread sleeps when the queue is empty, s.
    """

    def __init__(self, writer: BagWriter, idle_wait: float = 0.005) -> None:
        self.writer = writer
        self.queue: deque[tuple[int, int, bytes, int]] = deque()
        self._idle_wait = idle_wait
        self._pending_topics: deque[tuple[str, str, str, str]] = deque()
        self._topic_ids: dict[str, int] = {}
        self._registered = 0  # topics the writer has (ids below this one)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self.error: BaseException | None = None
        self.max_queue = 0
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    def add_topic(self, name: str, type_name: str, qos_yaml: str = "",
                  type_hash: str = "") -> int:
        """Register a topic (from any thread) and return its id.

        The id is allocated here; the topic reaches the file before any of its messages,
        because the thread registers pending topics before draining messages.
        """
        with self._lock:
            if name in self._topic_ids:
                return self._topic_ids[name]
            topic_id = len(self._topic_ids)
            self._topic_ids[name] = topic_id
            self._pending_topics.append((name, type_name, qos_yaml, type_hash))
        return topic_id

    def put(self, topic_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        """Enqueue one message (cheap; callable from executor callbacks)."""
        self.queue.append((topic_id, log_time, data, publish_time))

    def _register_pending(self) -> None:
        while self._pending_topics:
            name, type_name, qos_yaml, type_hash = self._pending_topics.popleft()
            self.writer.add_topic(name, type_name, qos_yaml, type_hash)
            self._registered += 1

    def _drain(self) -> int:
        q = self.queue
        write = self.writer.write
        n = 0
        if len(q) > self.max_queue:
            self.max_queue = len(q)
        self._register_pending()
        while q:  # this thread is the only consumer
            topic_id, log_time, data, publish_time = q.popleft()
            if topic_id >= self._registered:  # registered after the look above
                self._register_pending()
            write(topic_id, log_time, data, publish_time)
            n += 1
        return n

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._drain() == 0:
                    self.writer.tick()
                    self._wake.wait(self._idle_wait)
                    self._wake.clear()
            self._drain()
        except BaseException as exc:  # noqa: BLE001 - reported by close()
            self.error = exc

    def derived(self) -> dict[str, int]:
        """The derived messages written, by topic (``/tf``, ``/tf_static``; none if the
        writer derives none)."""
        return dict(getattr(self.writer, "derived", {}))

    def close(self) -> Path:
        """Drain the queue, finish the file and ``metadata.yaml``.

        Returns
        -------
        pathlib.Path
            The bag directory.

        Raises
        ------
        BaseException
            Whatever stopped the writer thread, after finishing what can be finished.
        """
        self._stop.set()
        self._wake.set()
        self._thread.join()
        if self.error is None:
            self._drain()
        path = self.writer.close()
        if self.error is not None:
            raise self.error
        return path
