"""MCAP recordings: the writer every recorder uses and the reader metrics, replay and export use.

Layout of a telerobot recording (docs/ARCHITECTURE.md, Recording):

* profile ``""``; one channel per relative topic (``slave/state``, the key expression
  without ``telerobot/<robot>/``), ``message_encoding="msgpack"``, each with a
  ``jsonschema`` schema of its message type;
* ``log_time`` = receive time at the recorder, ``publish_time`` = the message's
  ``stamp_ns``, ``sequence`` = its ``seq`` (low 32 bits: MCAP's field is uint32);
* zstd chunks closed when they reach ``chunk_size`` bytes or are ``flush_interval_s`` old,
  and the file flushed after each chunk, so a killed recorder loses at most about a second
  (written by :class:`common.mcap_writer.ChunkedWriter`: mcap's Writer's bytes, cheaper);
* metadata ``telerobot`` at start (scenario, config JSON, versions, git revision, robot,
  started_at) and ``counts`` at close (per-topic messages, ``seq`` gaps, rejected and
  unreadable payloads). A file without ``counts`` and a footer lost its recorder
  (``telerobot repair`` rewrites it complete).

Every metadata value is a string (MCAP metadata is ``str -> str``); structured values are
JSON. :func:`read_recording` reads complete files and files of killed recorders alike
(up to the last complete chunk) and raises :class:`RecordingError` for anything else.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import platform
import struct
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np

from common.bus import SeqTracker
from common.errors import MessageError, RecordingError
from common.mcap_writer import ChunkedWriter
from common.messages import Message, peek_header, type_for_topic

log = logging.getLogger(__name__)

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
DEFAULT_CHUNK_SIZE = 512 * 1024  # [bytes] uncompressed size that closes a chunk
DEFAULT_FLUSH_INTERVAL_S = 0.5  # [s] oldest an open chunk may get before it is written


def versions() -> dict[str, str]:
    """Versions of the software that shapes a recording (missing packages: 'absent')."""
    out = {"python": platform.python_version()}
    for dist in ("telerobot", "eclipse-zenoh", "mujoco", "numpy", "mcap"):
        try:
            from importlib.metadata import version

            out[dist.replace("eclipse-", "")] = version(dist)
        except Exception:  # PackageNotFoundError, or a broken install: record, don't fail
            out[dist.replace("eclipse-", "")] = "absent"
    return out


def git_revision() -> str:
    """The commit the running code comes from (``+dirty`` with uncommitted changes to
    tracked files), or ``unknown`` outside a git checkout; a recording names the code
    that made it (docs/decisions.md, Recording and replay)."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        rev = subprocess.run(
            ["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):  # no git, not a checkout, a slow disk
        return "unknown"
    return f"{rev}+dirty" if dirty else rev or "unknown"


def _meta_str(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)


# =============================================================================== writer
class RecordingWriter:
    """Writes one telerobot MCAP file; a context manager that always finishes the file.

    Not thread-safe: one thread writes (see :class:`common.recorder.Recorder`).

    ``metadata`` keys go into the ``telerobot`` metadata record; ``versions`` and
    ``started_at`` are filled in unless given. ``config`` may be a dict (stored as JSON).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        metadata: dict | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,  # [bytes]
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,  # [s]
        clock=time.monotonic,
    ) -> None:
        if chunk_size < 1024:
            raise RecordingError(f"chunk_size {chunk_size} B is too small (>= 1024 B)")
        if not flush_interval_s > 0:
            raise RecordingError(f"flush_interval_s must be > 0 s, got {flush_interval_s!r}")
        self.path = os.fspath(path)
        self.flush_interval_s = flush_interval_s
        self._clock = clock
        try:
            parent = os.path.dirname(os.path.abspath(self.path))
            os.makedirs(parent, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"cannot create recording {self.path!r}: {exc.strerror or exc}") from None
        # chunks are closed here (size or age), and each is flushed at once
        self.chunk_size = chunk_size
        self._w = ChunkedWriter(self._file, profile="", library="telerobot")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.tracker = SeqTracker()
        self.rejected: defaultdict[str, Counter[str]] = defaultdict(Counter)
        self.written = 0
        self._chunk_opened = 0.0
        self._closed = False
        meta = {"scenario": "", "robot": "baxter", "config": {}}
        meta.update(metadata or {})
        meta.setdefault("versions", versions())
        meta.setdefault("git_revision", git_revision())
        meta.setdefault("started_at", _dt.datetime.now(_dt.UTC).isoformat())
        self.add_metadata("telerobot", meta)
        self._file.flush()

    # -- writing -------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            mtype = type_for_topic(topic)  # MessageError on an unknown topic
            sid = self._schemas.get(mtype.TYPE)
            if sid is None:
                sid = self._w.register_schema(
                    name=f"telerobot.{mtype.TYPE}", encoding=SCHEMA_ENCODING, data=mtype.json_schema_text().encode()
                )
                self._schemas[mtype.TYPE] = sid
            cid = self._w.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=sid, metadata={"type": mtype.TYPE}
            )
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> bool:
        """Append one encoded message; returns False (and counts it) if it cannot be written.

        ``publish_time_ns`` defaults to the message's ``stamp_ns``. A payload whose
        ``seq``/``stamp_ns`` cannot be read, or on an unknown topic, is counted, not written.
        """
        if self._closed:
            raise RecordingError(f"recording {self.path!r} is closed")
        try:
            self._channels.get(topic) or self._channel(topic)
        except MessageError:
            self.rejected[topic]["unknown topic"] += 1
            return False
        h = peek_header(data)
        if h is None:
            self.tracker.unreadable[topic] += 1
            return False
        src, seq, stamp = h
        pub_ns = stamp if publish_time_ns is None else int(publish_time_ns)
        self.append(topic, bytes(data), int(log_time_ns), src, seq, pub_ns)
        self.maybe_flush()
        return True

    def append(self, topic: str, data: bytes, log_time_ns: int, src: int, seq: int, stamp_ns: int) -> None:
        """Append a payload whose header the caller has read (the recorder's validation
        gives it): the hot path, without a second look at the bytes. ``stamp_ns`` is the
        publish time; the chunk is closed when full, its age is :meth:`maybe_flush`'s."""
        if self._closed:
            raise RecordingError(f"recording {self.path!r} is closed")
        cid = self._channels.get(topic) or self._channel(topic)
        self.tracker.note(topic, src, seq)
        w = self._w
        if not w.pending:
            self._chunk_opened = self._clock()
        w.add_message(cid, log_time_ns, data, stamp_ns, seq & 0xFFFFFFFF)
        self.written += 1
        if w.pending_bytes >= self.chunk_size:
            self.flush()

    def reject(self, topic: str, reason: str) -> None:
        """Count a payload the caller refused (e.g. failed validation) under ``reason``."""
        self.rejected[topic][reason] += 1

    def maybe_flush(self) -> bool:
        """Write the open chunk if it is ``flush_interval_s`` old; call it when idle too."""
        if self._w.pending and self._clock() - self._chunk_opened >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk and flush it to the OS (survives a SIGKILL of this process)."""
        if self._closed:
            return
        self._w.flush()  # finishes the chunk in progress and flushes the stream

    def add_metadata(self, name: str, data: dict) -> None:
        """A metadata record; non-string values are stored as JSON."""
        self._w.add_metadata(name, {str(k): _meta_str(v) for k, v in data.items()})

    # -- closing -------------------------------------------------------------------
    def counts(self) -> dict:
        """Per-topic message counts, ``seq`` gaps, rejected (per reason) and unreadable payloads."""
        t = self.tracker
        return {
            "messages": dict(sorted(t.counts.items())),
            "seq_gaps": dict(sorted(t.gaps.items())),
            "rejected": {k: dict(v) for k, v in sorted(self.rejected.items())},
            "unreadable": dict(sorted(t.unreadable.items())),
            "total": self.written,
        }

    def close(self) -> None:
        """Write the ``counts`` metadata and the summary; idempotent."""
        if self._closed:
            return
        try:
            c = self.counts()
            c["stopped_at"] = _dt.datetime.now(_dt.UTC).isoformat()
            self.add_metadata("counts", c)
            self._w.finish()
        finally:
            self._closed = True
            self._file.close()
        log.info("recording %s closed: %d messages", self.path, self.written)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# =============================================================================== reader
@dataclass
class _Channel:
    id: int
    topic: str
    encoding: str
    schema_name: str
    schema: bytes


@dataclass
class Recording:
    """A telerobot MCAP file read back; see :func:`read_recording`.

    ``complete`` is False for a file without a valid end (a killed recorder): its messages
    are readable up to ``damage`` (what stopped the read), ``recovered`` says how many.
    """

    path: str
    metadata: dict[str, dict] = field(default_factory=dict)
    complete: bool = True
    damage: str = ""
    recovered: int = 0
    counts: Counter = field(default_factory=Counter)  # messages per topic (as read)
    undecodable: Counter = field(default_factory=Counter)  # per topic, from messages()/series()
    start_ns: int | None = None  # first log_time
    end_ns: int | None = None  # last log_time
    _channels: dict[int, _Channel] = field(default_factory=dict, repr=False)
    # (offset, message_start_time, message_end_time) of each chunk, from the summary of a complete file
    _chunks: list[tuple[int, int, int]] = field(default_factory=list, repr=False)

    # -- contents ----------------------------------------------------------------
    def topics(self) -> list[str]:
        return sorted({c.topic for c in self._channels.values() if self.counts.get(c.topic)})

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def channel_schema(self, topic: str) -> tuple[str, bytes]:
        """(schema name, schema data) of a topic's channel."""
        for c in self._channels.values():
            if c.topic == topic:
                return c.schema_name, c.schema
        raise RecordingError(f"{self.path}: no topic {topic!r}; topics: {', '.join(self.topics()) or 'none'}")

    def raw(
        self, topic: str | list[str] | None = None, start_ns: int | None = None
    ) -> Iterator[tuple[str, int, int, bytes]]:
        """(topic, log_time_ns, publish_time_ns, bytes) in file order, up to any damage.

        ``start_ns``: only messages logged at or after it; a complete file starts reading
        at the first chunk that reaches it (its chunk index), so a seek costs one chunk.
        """
        want = None if topic is None else ({topic} if isinstance(topic, str) else set(topic))
        from mcap.records import Message as McapMessage

        offset = 0
        if start_ns is not None:
            # the first chunk ending at or after start_ns: every chunk before it ends earlier
            later = [c for c in self._chunks if c[2] >= start_ns]
            offset = min(later)[0] if later and len(later) < len(self._chunks) else 0
        for rec in _records(self.path, offset=offset):
            if isinstance(rec, McapMessage):
                ch = self._channels.get(rec.channel_id)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                if start_ns is not None and rec.log_time < start_ns:
                    continue
                yield ch.topic, rec.log_time, rec.publish_time, rec.data

    def messages(self, topic: str | list[str] | None = None) -> Iterator[tuple[str, int, Message]]:
        """(topic, log_time_ns, decoded message); undecodable ones counted in ``undecodable``."""
        types: dict[str, type[Message] | None] = {}
        for t, log_ns, _, data in self.raw(topic):
            mtype = types.get(t, Message)
            if mtype is Message:
                try:
                    mtype = type_for_topic(t)
                except MessageError:
                    mtype = None
                types[t] = mtype
            if mtype is None:
                self.undecodable[t] += 1
                continue
            try:
                yield t, log_ns, mtype.from_bytes(data)
            except MessageError as exc:
                self.undecodable[t] += 1
                log.debug("%s: undecodable message on %s: %s", self.path, t, exc)

    def series(self, topic: str) -> dict[str, np.ndarray]:
        """Every scalar/vector field of ``topic`` stacked over messages, plus ``log_time_ns``.

        Keyed records are flattened with dots (``arms.right.d``); strings become str
        arrays; fields whose shape varies between messages (superpixel centroids) and
        bytes/record lists are left out. ``rec.series("slave/state")["q"]`` is (N, 7).
        """
        cols: dict[str, list] = defaultdict(list)
        times: list[int] = []
        for _, log_ns, msg in self.messages(topic):
            times.append(log_ns)
            _flatten(msg, "", cols)
        out: dict[str, np.ndarray] = {"log_time_ns": np.asarray(times, dtype=np.int64)}
        n = len(times)
        for name, vals in cols.items():
            if len(vals) != n:
                continue
            try:
                out[name] = np.stack([np.asarray(v) for v in vals]) if n else np.zeros(0)
            except ValueError:  # ragged: variable-size arrays
                log.debug("series %s: field %s varies in shape; left out", topic, name)
        return out


def _flatten(obj: Any, prefix: str, cols: dict[str, list]) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = prefix + f.name
        if isinstance(v, (bool, int, float, str, np.ndarray)):
            cols[name].append(v)
        elif isinstance(v, dict):
            for k, r in v.items():
                if is_dataclass(r):
                    _flatten(r, f"{name}.{k}.", cols)


def _records(path: str, stats: dict | None = None, offset: int = 0):
    """MCAP records of ``path`` in order (from the record at byte ``offset``, 0: the start);
    stops (recording why in ``stats``) at the first damage."""
    import zstandard
    from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
    from mcap.stream_reader import StreamReader

    try:
        size = os.path.getsize(path)
        f = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"cannot open recording {path!r}: {exc.strerror or exc}") from None
    with f:
        if offset:
            f.seek(offset)
        reader = StreamReader(f, skip_magic=bool(offset), validate_crcs=True, record_size_limit=max(size, 1024))
        try:
            yield from reader.records
        except (
            McapError,
            struct.error,
            zstandard.ZstdError,
            ValueError,
            UnicodeDecodeError,
            MemoryError,
            KeyError,
        ) as exc:  # what a torn or corrupted record raises in mcap 1.6
            if stats is None:
                return
            at = f.tell()
            if isinstance(exc, (EndOfFile, RecordLengthLimitExceeded)) or at >= size:
                stats["truncated"] = True
                stats["damage"] = (
                    f"file ends mid-record after {size} bytes, without a footer (recorder killed, or file truncated)"
                )
            else:
                stats["damage"] = f"corrupt data before byte {at} of {size} ({type(exc).__name__}: {str(exc)[:120]})"


def read_recording(path: str | os.PathLike, *, salvage: bool = False) -> Recording:
    """Open a telerobot MCAP file (complete, or cut short by a killed recorder).

    A file that simply ends early (killed recorder, copy cut short) is readable up to its
    last complete chunk: ``complete`` is False and ``recovered`` counts the messages.
    Raises :class:`RecordingError` with a clear message for a missing, empty or non-MCAP
    file, one that ends before its first complete chunk, or one corrupted in the middle
    of its data (unless ``salvage``: then it is read up to the corruption).
    """
    from mcap.records import Channel, DataEnd, Footer, Header, Metadata, Schema
    from mcap.records import Message as McapMessage

    path = os.fspath(path)
    if not os.path.exists(path):
        raise RecordingError(f"no such recording: {path!r}")
    if os.path.isdir(path):
        raise RecordingError(f"{path!r} is a directory, not an MCAP recording")
    size = os.path.getsize(path)
    if size == 0:
        raise RecordingError(f"{path!r} is empty (0 bytes), not an MCAP recording")
    with open(path, "rb") as f:
        magic = f.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise RecordingError(f"{path!r} is not an MCAP file (bad magic {magic[:8]!r})")
    rec = Recording(path=path)
    schemas: dict[int, Schema] = {}
    stats: dict = {}
    seen_header = seen_footer = seen_data_end = False
    for r in _records(path, stats):
        if isinstance(r, McapMessage):
            ch = rec._channels.get(r.channel_id)
            if ch is None:
                continue
            rec.counts[ch.topic] += 1
            rec.recovered += 1
            rec.start_ns = r.log_time if rec.start_ns is None else min(rec.start_ns, r.log_time)
            rec.end_ns = r.log_time if rec.end_ns is None else max(rec.end_ns, r.log_time)
        elif isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            if r.id not in rec._channels:
                s = schemas.get(r.schema_id)
                rec._channels[r.id] = _Channel(
                    r.id, r.topic, r.message_encoding, s.name if s else "", bytes(s.data) if s else b""
                )
        elif isinstance(r, Metadata):
            rec.metadata[r.name] = {k: _parse_meta(v) for k, v in r.metadata.items()}
        elif isinstance(r, Header):
            seen_header = True
        elif isinstance(r, DataEnd):
            seen_data_end = True
        elif isinstance(r, Footer):
            seen_footer = True
    if not seen_header:
        raise RecordingError(f"{path!r} is not a readable MCAP file: {stats.get('damage', 'no header record')}")
    rec.complete = seen_footer and "damage" not in stats
    rec.damage = stats.get("damage", "")
    if not rec.complete and not seen_data_end:
        if not stats.get("truncated") and not salvage:
            raise RecordingError(f"{path!r} is corrupt: {rec.damage}; {rec.recovered} messages before it")
        if rec.recovered == 0:
            raise RecordingError(f"{path!r} holds no complete chunk of messages: {rec.damage}")
    if not rec.complete:
        log.warning("%s is incomplete (%s); recovered %d messages", path, rec.damage, rec.recovered)
    else:
        rec._chunks = _chunk_index(path)
    return rec


def _chunk_index(path: str) -> list[tuple[int, int, int]]:
    """(offset, message_start_time, message_end_time) per chunk from a complete file's summary."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, struct.error):  # no usable summary: reads start at 0
        return []
    if summary is None:
        return []
    return sorted((c.chunk_start_offset, c.message_start_time, c.message_end_time) for c in summary.chunk_indexes)


def _parse_meta(v: str) -> Any:
    """Metadata values were written as JSON when not strings; strings stay strings."""
    if v[:1] in "{[" or v in ("true", "false", "null") or (v[:1].isdigit() or v[:1] == "-"):
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v
