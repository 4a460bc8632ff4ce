"""The recorder: a bus tap that writes every payload to MCAP.

docs/ARCHITECTURE.md, Recording and Receive path. Over Zenoh the tap is a ring channel
(``ZenohBus.tap_drain``): Zenoh buffers the samples in its native layer and one writer
thread drains them in batches, validates each payload against its topic's type and
writes it, so no Python runs on Zenoh's threads and a slow disk or a burst never blocks
the transport. Elsewhere (in-process, tests) transport callbacks enqueue ``(topic, bytes,
recv_ns)`` for the same writer thread. ``log_time`` is the receive time at the recorder
(over Zenoh the arrival stamp of its session). ``seq`` gaps are counted per publisher (src).

Per message the writer does what the file needs and no more (docs/decisions.md,
Recording and replay): ``Message.check_bytes`` (the decoder's checks without building the
message) gives the header the seq tracking and the MCAP record take, and
:class:`common.mcap_writer.ChunkedWriter` packs the record in one call.

A payload that fails validation is not written to its channel: it is counted as
rejected (per topic and reason, in the ``counts`` metadata) and reported once per
(topic, reason) on ``recorder/event``, then at most once a second with the running count.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable

from common.bus import Bus
from common.errors import MessageError, RecordingError
from common.messages import Event, type_for_topic
from common.recording import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL_S, RecordingWriter

log = logging.getLogger(__name__)

EVENT_TOPIC = "recorder/event"
_STOP = object()
DRAIN_BATCH = 1024  # samples taken from Zenoh's ring per writer cycle
# [s] the writer's nap once it has emptied the ring: log_time is stamped on arrival, so
# only the ring waits (TAP_CAPACITY: 10 s at 100 k msg/s); a shorter nap costs every
# recorder CPU (idle, loaded host: 6.4 % of a core at 0.5 ms, 1.8 % at 5 ms)
IDLE_SLEEP_S = 0.005


class Recorder:
    """Records ``telerobot/<robot>/<pattern>`` of ``bus`` into the MCAP file ``path``.

    ``threaded=False`` writes in the caller's thread under a lock (in-process runtime,
    where taps fire synchronously and determinism matters more than decoupling).
    Use as a context manager, or call :meth:`close`; the file is always finished.
    """

    def __init__(
        self,
        bus: Bus,
        path: str,
        metadata: dict | None = None,
        pattern: str = "**",
        *,
        threaded: bool = True,
        validate: bool = True,
        publish_events: bool = True,
        chunk_size: int = DEFAULT_CHUNK_SIZE,  # [bytes]
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,  # [s]
        max_queue: int = 2_000_000,
    ) -> None:
        self.bus = bus
        self.path = path
        self.pattern = pattern
        self.validate = validate
        meta = {"robot": getattr(bus, "robot", "baxter"), "topics": pattern}
        meta.update(metadata or {})
        self.writer = RecordingWriter(path, metadata=meta, chunk_size=chunk_size, flush_interval_s=flush_interval_s)
        self._checks: dict[str, Callable[[bytes], tuple[int, int, int]] | None] = {}  # None: unknown topic
        self._event_pub = bus.publisher(EVENT_TOPIC) if publish_events else None
        self._reported: dict[tuple[str, str], float] = {}
        self.rejected: Counter[str] = Counter()  # per reason, all topics
        self.dropped = 0  # payloads lost to a full queue (should stay 0)
        self.max_backlog = 0
        self._error: BaseException | None = None
        self._closed = False
        self._lock = threading.RLock()  # re-entrant: a rejection event is tapped back in (unthreaded)
        self._threaded = threaded
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._max_queue = max_queue
        self._thread: threading.Thread | None = None
        self._drain = None
        self._idle_marks: queue.SimpleQueue[threading.Event] = queue.SimpleQueue()
        self._token = None
        try:  # presence: a recorder is up (not a writer role: any number may run)
            from common.presence import NodeToken

            self._token = bus.declare_token(NodeToken("recorder", bus.src, bus.now_ns(), "start", os.getpid()).key)
        except NotImplementedError:
            pass
        tap_drain = getattr(bus, "tap_drain", None)
        if threaded and tap_drain is not None:
            self._drain = tap_drain(pattern)
            if not getattr(bus, "arrival_stamps", False):
                log.info("the bus does not stamp samples on arrival: log_time is when the writer takes them")
            self._thread = threading.Thread(target=self._run_drained, name="recorder-writer", daemon=True)
            self._thread.start()
        else:
            if threaded:
                self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
                self._thread.start()
            bus.tap(self._on_payload, pattern)
        log.info("recording %s of robot %s into %s", pattern, meta["robot"], path)

    # -- transport side (any thread) ------------------------------------------------
    def _on_payload(self, topic: str, data: bytes, recv_ns: int) -> None:
        if self._closed:
            return
        if not self._threaded:
            with self._lock:
                if not self._closed:
                    self._write(((topic, bytes(data), recv_ns),))
            return
        if self._q.qsize() >= self._max_queue:
            self.dropped += 1
            return
        self._q.put((topic, bytes(data), recv_ns))

    # -- writer side ------------------------------------------------------------------
    def _run(self) -> None:
        w = self.writer
        timeout = w.flush_interval_s / 4
        try:
            while True:
                try:
                    item = self._q.get(timeout=timeout)
                except queue.Empty:
                    w.maybe_flush()
                    continue
                if item is _STOP:
                    break
                if callable(item):  # a wait_idle marker
                    item()
                    continue
                self._write((item,))
                backlog = self._q.qsize()
                if backlog > self.max_backlog:
                    self.max_backlog = backlog
        except BaseException as exc:  # disk full, ...: keep it for close() to raise
            self._error = exc
            log.error("recorder writer stopped: %s", exc)

    def _run_drained(self) -> None:
        w, drain, marks = self.writer, self._drain, self._idle_marks
        assert drain is not None
        try:
            while not self._closed:
                waiting = []  # wait_idle marks given before this drain: set once it empties the ring
                while not marks.empty():
                    waiting.append(marks.get_nowait())
                items = drain.drain(DRAIN_BATCH)
                if items:
                    self._write(items)
                w.maybe_flush()
                if len(items) == DRAIN_BATCH:  # more is waiting
                    for m in waiting:
                        marks.put(m)
                    continue
                for m in waiting:
                    m.set()
                time.sleep(IDLE_SLEEP_S)
            self._write(drain.drain(10**9))  # what arrived until the subscriber went away
        except BaseException as exc:  # disk full, ...: keep it for close() to raise
            self._error = exc
            log.error("recorder writer stopped: %s", exc)

    def _write(self, items: Iterable[tuple[str, bytes, int]]) -> None:
        """Validate and write ``(topic, payload, recv_ns)`` items: the writer's hot loop.

        Validation is ``check_bytes`` of the topic's type (``from_bytes``'s checks without
        building the message), whose header (src, seq, stamp) the writer takes as it is."""
        w = self.writer
        if not self.validate:
            for topic, data, recv_ns in items:
                if not w.write(topic, data, recv_ns):
                    self._reject(topic, "unreadable", "seq/stamp_ns unreadable", count=False)
            return
        append, checks = w.append, self._checks
        for topic, data, recv_ns in items:
            check = checks.get(topic)
            if check is None:
                if topic not in checks:
                    check = checks[topic] = self._check_for(topic)
                if check is None:
                    self._reject(topic, "unknown topic", f"no message type for {topic!r}")
                    continue
            try:
                src, seq, stamp = check(data)
            except MessageError as err:
                self._reject(topic, err.reason, str(err))
                continue
            append(topic, data, recv_ns, src, seq, stamp)

    @staticmethod
    def _check_for(topic: str) -> Callable[[bytes], tuple[int, int, int]] | None:
        try:
            return type_for_topic(topic).check_bytes
        except MessageError:
            return None

    def _reject(self, topic: str, reason: str, detail: str, count: bool = True) -> None:
        if count:
            self.writer.reject(topic, reason)
        self.rejected[reason] += 1
        key = (topic, reason)
        now = time.monotonic()
        last = self._reported.get(key)
        if last is not None and now - last < 1.0:
            return
        self._reported[key] = now
        n = self.writer.rejected[topic][reason] or self.writer.tracker.unreadable[topic]
        if last is None:
            log.warning("recorder rejected a message on %s: %s (logged once per reason)", topic, detail)
        if self._event_pub is not None and topic != EVENT_TOPIC:
            try:
                self._event_pub.publish(
                    Event(
                        node="recorder",
                        kind="rejected",
                        reason=reason[:256],
                        detail=f"{topic}: {detail} ({n} so far)"[:4096],
                    )
                )
            except Exception as exc:  # the bus may be closing: counting matters, the event less
                log.debug("could not publish recorder event: %s", exc)

    # -- control ------------------------------------------------------------------------
    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Wait until every payload received so far is written (tests, shutdown)."""
        if not self._threaded:
            return True
        done = threading.Event()
        if self._drain is not None:
            self._idle_marks.put(done)  # set once the writer next finds Zenoh's ring empty
        else:
            self._q.put(done.set)  # a marker: the writer thread reaches it after what came before
        return done.wait(timeout_s)

    def counts(self) -> dict:
        c = self.writer.counts()
        c["dropped"] = self.dropped
        c["publishers"] = dict(self.writer.tracker.publishers)
        c["seq_jumps"] = dict(self.writer.tracker.jumps)
        return c

    def close(self, timeout_s: float = 30.0) -> dict:
        """Stop recording, write the rest, finish the file; returns :meth:`counts`."""
        if self._closed:
            return self.counts()
        if self._drain is not None:
            self.wait_idle(min(timeout_s, 10.0))  # what Zenoh holds now is written before stopping
        self._closed = True
        if self._token is not None:
            self._token.undeclare()
        if self._thread is not None:
            self._q.put(_STOP)
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("recorder writer did not drain within %.0f s; finishing the file anyway", timeout_s)
        with self._lock:
            if self.dropped:
                self.writer.add_metadata("recorder", {"dropped": self.dropped})
            self.writer.close()
        if self._error is not None:
            raise RecordingError(f"recording {self.path!r} failed: {self._error}") from self._error
        return self.counts()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def format_counts(counts: dict) -> str:
    """Human summary of :meth:`Recorder.counts` for the CLI."""
    lines = [f"{counts.get('total', 0)} messages"]
    gaps = counts.get("seq_gaps", {})
    for topic, n in counts.get("messages", {}).items():
        lines.append(f"  {topic:28s} {n:9d} messages  {gaps.get(topic, 0):6d} seq gaps")
    for topic, reasons in counts.get("rejected", {}).items():
        for reason, n in reasons.items():
            lines.append(f"  {topic:28s} {n:9d} rejected ({reason})")
    for topic, n in counts.get("seq_jumps", {}).items():
        lines.append(f"  {topic:28s} {n:9d} absurd seq jumps (not counted as gaps)")
    for topic, n in counts.get("unreadable", {}).items():
        lines.append(f"  {topic:28s} {n:9d} unreadable")
    if counts.get("dropped"):
        lines.append(f"  {counts['dropped']} payloads dropped (recorder queue full)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- benchmark
def bench_messages(n: int, src: int = 1) -> list[bytes]:
    """``n`` encoded slave/state messages of one publisher (seq 1..n, stamps now): the
    payloads both recording benchmarks write."""
    import msgpack
    import numpy as np

    from common.messages import SlaveState

    d = SlaveState(q=np.linspace(-1, 1, 7), t=1.0).to_dict()
    d["src"] = src
    now = time.time_ns()
    out = []
    for i in range(1, n + 1):
        d["seq"], d["stamp_ns"] = i, now - (n - i) * 1_000
        out.append(msgpack.packb(d, use_bin_type=True))
    return out


def bench_mcap_write(n_messages: int = 50_000) -> dict:
    """The mcap writer alone on the recorder's messages: zstd chunks of the recorder's size,
    one channel, into a file; the floor the recorder's own work is compared with."""
    import tempfile

    from mcap.writer import CompressionType, Writer

    msgs = bench_messages(n_messages)
    with tempfile.TemporaryDirectory() as tmp, open(os.path.join(tmp, "mcap.mcap"), "wb") as f:
        t0 = time.perf_counter()
        w = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(profile="", library="bench")
        sid = w.register_schema(name="telerobot.SlaveState", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="slave/state", message_encoding="msgpack", schema_id=sid)
        for i, data in enumerate(msgs, 1):
            w.add_message(channel_id=cid, log_time=i, publish_time=i, data=data, sequence=i)
        w.finish()
        wall = time.perf_counter() - t0
    return {"messages": n_messages, "wall_s": wall, "msgs_per_s": n_messages / wall}


def bench_recording_write(n_messages: int = 50_000) -> dict:
    """The recorder's own writer (:class:`RecordingWriter` without validation: seq
    tracking, channels, :class:`common.mcap_writer.ChunkedWriter`) on the same messages
    as :func:`bench_mcap_write`, into a file."""
    import tempfile

    from common.messages import peek_header

    msgs = bench_messages(n_messages)
    headers = [peek_header(m) or (0, 0, 0) for m in msgs]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        w = RecordingWriter(os.path.join(tmp, "w.mcap"), metadata={"versions": {}, "git_revision": "bench"})
        append = w.append
        for i, (data, (src, seq, stamp)) in enumerate(zip(msgs, headers, strict=True), 1):
            append("slave/state", data, i, src, seq, stamp)
        w.close()
        wall = time.perf_counter() - t0
    return {"messages": n_messages, "wall_s": wall, "msgs_per_s": n_messages / wall}


def bench_record(n_messages: int = 100_000, *, timeout_s: float = 120.0) -> dict:
    """Sustained recording throughput over a real Zenoh loopback link.

    A publisher subprocess sends ``n_messages`` pre-encoded ``slave/state`` messages as
    fast as it can to this process's recorder (opened as `telerobot record` opens it);
    throughput is what the recorder wrote (validated, every one: ``lost`` must be 0)
    divided by the time from its first write to its last. The publisher's own rate is
    reported too: a recorder that keeps up with it is limited by it; and the writer
    thread's CPU time per message (``cpu_us_per_msg``), which neighbours on a shared
    host disturb less than the wall clock. Uses a private port and robot name: nothing
    else is disturbed.
    """
    import subprocess
    import sys
    import tempfile

    from common.netconfig import NetConfig
    from common.waiting import free_port
    from common.zenoh_bus import ZenohBus

    robot = f"bench{os.getpid()}"
    ep = f"tcp/127.0.0.1:{free_port()}"
    with (
        tempfile.TemporaryDirectory() as tmp,
        ZenohBus.open(NetConfig(mode="peer", robot=robot, listen=(ep,), connect=()), direct_callbacks=False) as bus,
    ):
        rec = Recorder(bus, os.path.join(tmp, "bench.mcap"), {"scenario": "bench"}, publish_events=False)
        proc = subprocess.Popen(
            [sys.executable, "-m", "common.recorder", "--bench-publish", ep, robot, str(n_messages)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        counts = rec.writer.tracker.counts
        assert rec._thread is not None and rec._thread.ident is not None
        cpu_clock = time.pthread_getcpuclockid(rec._thread.ident)
        first = end = None
        n0 = cpu0 = cpu1 = 0.0
        try:
            deadline = time.monotonic() + timeout_s
            while counts["slave/state"] < n_messages and time.monotonic() < deadline:
                if proc.poll() is not None and proc.returncode != 0:
                    raise RecordingError(f"bench publisher failed: {proc.communicate()[1][-500:]}")
                if first is None and counts["slave/state"]:
                    first, n0, cpu0 = time.monotonic_ns(), counts["slave/state"], time.clock_gettime(cpu_clock)
                time.sleep(0.0005 if first is None else 0.005)
            end, cpu1 = time.monotonic_ns(), time.clock_gettime(cpu_clock)
            out, _ = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
        c = rec.close()
    got = c["messages"].get("slave/state", 0)
    wall = (end - first) / 1e9 if first is not None and end is not None else float("nan")
    sent_rate = float(out.strip().split()[-1]) if out.strip() else float("nan")
    return {
        "messages": got,
        "sent": n_messages,
        "lost": n_messages - got,
        "seq_gaps": c["seq_gaps"].get("slave/state", 0),
        "wall_s": wall,
        "msgs_per_s": got / wall if wall > 0 else 0.0,
        "publish_msgs_per_s": sent_rate,
        "cpu_us_per_msg": (cpu1 - cpu0) / (got - n0) * 1e6 if got > n0 else float("nan"),
    }


def _bench_publish(endpoint: str, robot: str, n: int) -> int:
    import zenoh

    from common.netconfig import NetConfig
    from common.zenoh_bus import ZenohBus

    msgs = bench_messages(n)
    with ZenohBus.open(NetConfig(mode="peer", robot=robot, connect=(endpoint,), listen=("tcp/127.0.0.1:0",))) as bus:
        # batched (not express, unlike the nodes' slave/state) and lossless: the recorder is
        # measured, not the one-write-per-message link a latency-first publisher makes
        pub = bus.session.declare_publisher(
            bus.key("slave/state"),
            encoding=zenoh.Encoding("application/msgpack;SlaveState"),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        deadline = time.monotonic() + 20
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                return 1
            time.sleep(0.01)
        time.sleep(0.1)
        put = pub.put
        t0 = time.perf_counter()
        for data in msgs:
            put(data)
        rate = n / (time.perf_counter() - t0)
        time.sleep(0.5)  # let the last messages leave before the session closes
    print(f"published {rate:.0f}", flush=True)
    return 0


if __name__ == "__main__":  # the benchmark's publisher process
    import sys

    if len(sys.argv) == 5 and sys.argv[1] == "--bench-publish":
        sys.exit(_bench_publish(sys.argv[2], sys.argv[3], int(sys.argv[4])))
    sys.exit("usage: python -m common.recorder --bench-publish ENDPOINT ROBOT N")
