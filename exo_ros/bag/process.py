"""A bag writer in its own process, fed through a pipe.

:class:`ProcessBagWriter` has the interface of
:class:`~exo_ros.bag.threaded.QueuedBagWriter` (``queue.append``, ``add_topic``, ``close``,
``error``, ``max_queue``), but the MCAP encoding, the zstd chunks and the derived ``/tf``
(:class:`~exo_ros.bag.tf.TfBagWriter`) run in a child process
(``python -m exo_ros.bag.process``). The recording process keeps only a sender thread that
frames the queued messages and writes them to the pipe (``os.write`` releases the
interpreter lock). A real-time loop in the recording process (the control host's
``record:=true``) therefore no longer shares its interpreter lock with the bag encoder:
with the writer thread, cycles of the 1 kHz host waited 0.5-5 ms for it.

The child finishes the bag (summary, ``metadata.yaml``) when its input ends, so a bag is
finished even when the recording process dies without closing it (SIGKILL included). It
runs in its own session: a Ctrl-C or a launcher's stop signal to the recording process's
group does not cut it short; it ends when the pipe does.

Frames on the pipe, little endian: ``u32 length, u16 topic, i64 log_time, i64 publish_time``
then ``length`` bytes. Topic :data:`TOPIC_FRAME` carries a topic registration (JSON); the
first frame is the writer's settings (JSON). At the end the child prints one JSON line on
its stdout: the bag directory and the counts.
"""

from __future__ import annotations

import json
import os
import select
import struct
import subprocess
import sys
import threading
from collections import deque
from pathlib import Path
from typing import Any

#: Frame header: payload length, topic id, log time (ns), publish time (ns).
HEADER = struct.Struct("<IHqq")
#: Topic id of a frame that registers a topic (payload: JSON name, type, qos, hash).
TOPIC_FRAME = 0xFFFF
#: Topic id of the settings frame (payload: JSON keyword arguments of the writer).
SETTINGS_FRAME = 0xFFFE
#: Most topics a bag can hold through the pipe (ids below the two control ids).
MAX_TOPICS = 0xFFFE
#: Pipe buffer the recording process asks for (Linux ``F_SETPIPE_SZ``), bytes.
PIPE_SIZE = 1 << 20
#: How long :meth:`ProcessBagWriter.close` waits for the child to finish the bag, s.
CLOSE_TIMEOUT_S = 120.0


class BagProcessError(RuntimeError):
    """The bag writer process failed (its exit code and what it printed)."""


class ProcessBagWriter:
    """Write a bag from a child process (see the module docstring).

    Parameters
    ----------
    settings : dict
        Keyword arguments of :func:`open_writer` (``bag_dir``, ``chunk_size``,
        ``chunk_interval``, ``split_size``, ``split_duration``, ``custom_data``,
        ``derive_tf``); JSON-serialisable.
    idle_wait : float
        How long the sender thread sleeps when the queue is empty, s.
    """

    def __init__(self, settings: dict[str, Any], idle_wait: float = 0.005) -> None:
        self.settings = dict(settings)
        self.queue: deque[tuple[int, int, bytes, int]] = deque()
        self.max_queue = 0
        self.error: BaseException | None = None
        #: the child's summary after :meth:`close` (bag directory, counts)
        self.summary: dict[str, Any] = {}
        self._idle_wait = idle_wait
        self._lock = threading.Lock()
        self._topic_ids: dict[str, int] = {}
        self._pending_topics: deque[tuple[int, bytes]] = deque()
        self._sent_topics = 0  # topic ids below this one reached the pipe
        self._stop = threading.Event()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "exo_ros.bag.process"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,  # a signal to our process group does not reach it
            close_fds=True,
        )
        self._fd = self._proc.stdin.fileno()
        try:
            import fcntl

            fcntl.fcntl(self._fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_SIZE)
        except OSError:
            pass  # the default pipe size: the sender thread just writes more often
        payload = json.dumps(self.settings).encode()
        self._write_all(HEADER.pack(len(payload), SETTINGS_FRAME, 0, 0) + payload)
        self._thread = threading.Thread(target=self._run, name="bag-sender", daemon=True)
        self._thread.start()

    # -- the recording process's side ----------------------------------------------------
    def add_topic(self, name: str, type_name: str, qos_yaml: str = "",
                  type_hash: str = "") -> int:
        """Register a topic (from any thread) and return its id; it reaches the child
        before any of its messages."""
        with self._lock:
            if name in self._topic_ids:
                return self._topic_ids[name]
            topic_id = len(self._topic_ids)
            if topic_id >= MAX_TOPICS:
                raise ValueError(f"{name}: a bag holds at most {MAX_TOPICS} topics")
            self._topic_ids[name] = topic_id
            payload = json.dumps([name, type_name, qos_yaml, type_hash]).encode()
            self._pending_topics.append((topic_id, payload))
        return topic_id

    def put(self, topic_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        """Enqueue one message (cheap; callable from executor callbacks)."""
        self.queue.append((topic_id, log_time, data, publish_time))

    def _write_all(self, buf: bytes | bytearray) -> None:
        view = memoryview(buf)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _send_pending_topics(self, out: bytearray) -> None:
        with self._lock:
            while self._pending_topics:
                topic_id, payload = self._pending_topics.popleft()
                out += HEADER.pack(len(payload), TOPIC_FRAME, 0, 0)
                out += payload
                self._sent_topics = topic_id + 1

    def _drain(self) -> int:
        q = self.queue
        if len(q) > self.max_queue:
            self.max_queue = len(q)
        out = bytearray()
        self._send_pending_topics(out)
        pack = HEADER.pack
        n = 0
        while q and len(out) < PIPE_SIZE:  # this thread is the only consumer
            topic_id, log_time, data, publish_time = q.popleft()
            if topic_id >= self._sent_topics:  # registered after the look above
                self._send_pending_topics(out)
            out += pack(len(data), topic_id, log_time, publish_time)
            out += data
            n += 1
        if out:
            self._write_all(out)
        return n

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._drain() == 0:
                    self._stop.wait(self._idle_wait)
            while self._drain():
                pass
        except BaseException as exc:  # noqa: BLE001 - reported by close() and .error
            self.error = self._child_error(exc)

    def _child_error(self, exc: BaseException) -> BaseException:
        if isinstance(exc, OSError):  # BrokenPipeError: the child is gone
            code = self._proc.poll()
            return BagProcessError(f"the bag writer process exited (code {code}): {exc}")
        return exc

    def derived(self) -> dict[str, int]:
        """The derived messages the child wrote, by topic (``/tf``, ``/tf_static``), as
        of :meth:`close` (empty before)."""
        return dict(self.summary.get("derived", {}))

    def detach(self) -> None:
        """A forced exit: send what is queued (bounded by the pipe) and end the pipe
        without waiting; the child still finishes the bag."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        try:
            self._proc.stdin.close()
        except OSError:
            pass

    def close(self) -> Path:
        """Send what is queued, end the pipe, wait until the child finished the bag.

        Returns
        -------
        pathlib.Path
            The bag directory.

        Raises
        ------
        BagProcessError
            If the child failed or did not finish within :data:`CLOSE_TIMEOUT_S`.
        """
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        try:  # ends the pipe (the child's end of input), then reads its summary
            out, _ = self._proc.communicate(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            self._proc.kill()
            raise BagProcessError(
                f"the bag writer process did not finish within {CLOSE_TIMEOUT_S:g} s"
            ) from exc
        lines = out.decode(errors="replace").strip().splitlines()
        if self._proc.returncode != 0 or not lines:
            raise BagProcessError(
                f"the bag writer process exited with code {self._proc.returncode}"
            ) from self.error
        self.summary = json.loads(lines[-1])
        if self.error is not None:
            raise self.error
        return Path(self.summary["bag_dir"])


# -- the child's side ---------------------------------------------------------------------
def open_writer(bag_dir: str, derive_tf: bool = True, **kw: Any) -> Any:
    """The bag writer the child runs: a :class:`~exo_ros.bag.tf.TfBagWriter` over a
    :class:`~exo_ros.bag.writer.BagWriter` (``kw``: the latter's settings)."""
    from exo_ros.bag.tf import TfBagWriter
    from exo_ros.bag.writer import BagWriter

    return TfBagWriter(BagWriter(Path(bag_dir), **kw), enabled=derive_tf)


def serve(fd: int, tick_s: float = 0.05) -> dict[str, Any]:
    """Read frames from ``fd`` until it ends, write them to the bag, finish it.

    Returns the summary printed by :func:`main`: ``bag_dir``, ``messages`` (written from
    the pipe), ``topics``, ``derived`` (``/tf``, ``/tf_static`` messages written).
    """
    buf = bytearray()
    writer: Any = None
    settings: dict[str, Any] = {}
    hsize, unpack = HEADER.size, HEADER.unpack_from
    messages = topics = 0
    ended = False
    try:
        while not ended:
            ready, _, _ = select.select([fd], [], [], tick_s)
            if not ready:
                if writer is not None:
                    writer.tick()  # closes a chunk that has been open long enough
                continue
            chunk = os.read(fd, PIPE_SIZE)
            if not chunk:
                ended = True
            buf += chunk
            pos = 0
            end = len(buf)
            while end - pos >= hsize:
                length, topic_id, log_time, pub_time = unpack(buf, pos)
                if end - pos - hsize < length:
                    break
                start = pos + hsize
                data = bytes(buf[start:start + length])
                pos = start + length
                if topic_id < MAX_TOPICS:
                    writer.write(topic_id, log_time, data, pub_time)
                    messages += 1
                elif topic_id == TOPIC_FRAME:
                    writer.add_topic(*json.loads(data))
                    topics += 1
                else:
                    settings = json.loads(data)
                    writer = open_writer(**settings)
            del buf[:pos]
    finally:
        if writer is not None:
            path = writer.close()
    if buf:
        print(f"[bag writer] {len(buf)} bytes of a truncated frame at the end of the input",
              file=sys.stderr, flush=True)
    if writer is None:
        raise SystemExit("[bag writer] no settings frame: nothing written")
    summary = {"bag_dir": str(path), "messages": messages, "topics": topics}
    derived = getattr(writer, "derived", None)  # TfBagWriter: /tf, /tf_static written
    if derived is not None:
        summary["derived"] = dict(derived)
    return summary


def main() -> int:
    """Entry point of the child: frames on stdin, the summary (one JSON line) on stdout."""
    import signal

    # the recording process ends us by ending the pipe (a SIGTERM sent to this process
    # itself still ends it at once)
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    try:  # a real-time parent's SCHED_FIFO is not ours: the encoder runs in its slack
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    summary = serve(sys.stdin.buffer.fileno())
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
