"""The bus interface shared by the Zenoh transport and the in-process simulated bus.

docs/ARCHITECTURE.md, Nodes and runtimes; Trust. Topics passed to a bus are relative
(``slave/state``); the bus adds the ``telerobot/<robot>/`` prefix on the wire. Each bus
session has a publisher id ``src`` (random, < 2**53, drawn when it opens). A publisher
stamps ``seq`` (+1 per message), ``stamp_ns`` (the bus clock) and ``src`` and encodes; a
subscription (:mod:`common.receive`) checks and decodes lazily, per publisher, with
per-topic receive semantics:

* ``latest``: ``take()`` returns at most the newest accepted message of the publisher it
  follows (commands, collision info);
* ``fifo``: ``take()`` returns every accepted message since the last call, in arrival
  order (the recorder, events).

Presence is tokens: a node declares ``@node/<role>/<src>/<start_ns>/<how>`` (relative to
the robot's prefix; Zenoh liveliness tokens over Zenoh, a registry in-process) and
anyone may watch them (:mod:`common.presence`).
"""

from __future__ import annotations

import logging
import random
import threading
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import msgpack

from common.errors import ConfigError
from common.messages import SRC_MAX, Message, type_for_topic
from common.receive import MODES, ReceiveLimits, RejectHook, Subscription, TakeoverHook, peek_header

log = logging.getLogger(__name__)

RawCallback = Callable[[str, bytes, int], None]  # (relative topic, payload, receive time [ns])
TokenCallback = Callable[[str, bool], None]  # (relative token key, alive)
TOKEN_ROOT = "@node"  # presence tokens live under telerobot/<robot>/@node/... (a verbatim chunk: no topic matches it)


class Receiver(Protocol):
    """What a transport delivers to: a :class:`Subscription`, or a stand-in (common.delay)."""

    topic: str

    def push(self, data: bytes, recv_ns: int) -> None: ...


def key_prefix(robot: str) -> str:
    if not robot or "/" in robot or "*" in robot or "$" in robot or robot.startswith("@"):
        raise ConfigError(f"robot name {robot!r} must be a non-empty key chunk without '/', '*', '$' or a leading '@'")
    return f"telerobot/{robot}/"


def random_src(rng: random.Random | None = None) -> int:
    """A publisher id: uniform in 1..SRC_MAX (0 means unknown)."""
    return (rng or random.SystemRandom()).randrange(1, SRC_MAX + 1)


def token_src(key: str) -> int | None:
    """The src of a presence token key ``@node/<role>/<src>/...``, or None."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == TOKEN_ROOT and parts[2].isdigit():
        return int(parts[2])
    return None


class Publisher:
    """Stamps, encodes and hands a message to the transport (one per topic and session)."""

    def __init__(self, topic: str, send: Callable[[str, bytes], None], clock: Callable[[], int], src: int = 0) -> None:
        self.topic = topic
        self._send = send
        self._clock = clock
        self.src = src
        self.seq = 0
        self._lock = threading.Lock()

    def publish(self, msg: Message) -> int:
        """Publish ``msg`` with the next seq, the bus clock and this session's src; returns the seq."""
        d = msg.to_dict()  # stamping the encoded dict avoids rebuilding the frozen dataclass
        with self._lock:
            self.seq += 1
            d["seq"], d["stamp_ns"], d["src"] = self.seq, self._clock(), self.src
            self._send(self.topic, msgpack.packb(d, use_bin_type=True))
            return self.seq


@dataclass
class SeqTracker:
    """Counts messages and ``seq`` gaps per topic from raw payloads (recorder, metrics).

    Gaps are counted per publisher (topic, src) and summed per topic, so a second
    publisher, a restart or an injected message is never a "gap" of another's sequence.
    A step of more than ``max_gap`` (an absurd seq: 2**63-1 after 1) is not a loss but a
    ``jump``, counted apart, so that one such message does not drown the real gaps.
    """

    max_publishers: int = 10_000  # (topic, src) pairs followed; more are counted, not followed
    max_gap: int = 1_000_000  # a step over this is a jump (at 1 kHz: 16 min of messages lost)
    counts: Counter[str] = field(default_factory=Counter)
    gaps: Counter[str] = field(default_factory=Counter)
    unreadable: Counter[str] = field(default_factory=Counter)
    publishers: Counter[str] = field(default_factory=Counter)  # publishers seen per topic
    jumps: Counter[str] = field(default_factory=Counter)  # per topic, steps over max_gap
    untracked: int = 0

    def __post_init__(self) -> None:
        self._last: dict[str, dict[int, int]] = {}  # topic -> src -> last seq (no tuple per message)
        self._followed = 0  # (topic, src) pairs in _last

    def add(self, topic: str, data: bytes) -> tuple[int, int] | None:
        """(seq, stamp_ns) of the payload after counting it, or None if unreadable."""
        h = peek_header(data)
        if h is None:
            self.unreadable[topic] += 1
            return None
        src, seq, stamp = h
        self.note(topic, src, seq)
        return seq, stamp

    def note(self, topic: str, src: int, seq: int) -> None:
        """Count one message whose header was read already (the recorder's validation)."""
        self.counts[topic] += 1
        pubs = self._last.get(topic)
        if pubs is None:
            pubs = self._last[topic] = {}
        last = pubs.get(src)
        if last is not None and seq == last + 1:  # the common case first
            pubs[src] = seq
            return
        if last is None:
            if self._followed >= self.max_publishers:
                self.untracked += 1
                return
            self._followed += 1
            self.publishers[topic] += 1
        elif seq > last + 1 + self.max_gap:
            self.jumps[topic] += 1
        elif seq > last + 1:
            self.gaps[topic] += seq - last - 1
        if last is None or seq > last:
            pubs[src] = seq


class Bus(ABC):
    """One interface, two transports (Zenoh, in-process)."""

    robot: str = "baxter"
    src: int = 0  # this session's publisher id
    limits: ReceiveLimits = ReceiveLimits()
    _pub_cache: dict[str, Publisher]  # made on first use: subclasses need not call an __init__

    @abstractmethod
    def now_ns(self) -> int:
        """The bus clock: wall clock (Zenoh) or simulated time (in-process)."""

    @abstractmethod
    def _send(self, topic: str, data: bytes) -> None:
        """Put encoded bytes on the wire for a relative topic."""

    @abstractmethod
    def _attach(self, sub: Receiver) -> None:
        """Start delivering payloads of ``sub.topic`` to ``sub`` (push, or drain for a Subscription)."""

    @abstractmethod
    def tap(self, callback: RawCallback, pattern: str = "**") -> None:
        """Deliver every payload under ``telerobot/<robot>/<pattern>`` raw (the recorder)."""

    def publisher(self, topic: str) -> Publisher:
        """The session's publisher of ``topic`` (one per topic, so one seq per (topic, src))."""
        pubs = self.__dict__.get("_pub_cache")
        if pubs is None:
            pubs = self._pub_cache = {}
        pub = pubs.get(topic)
        if pub is None:
            type_for_topic(topic)  # fail early on a topic nobody could decode
            pub = pubs[topic] = Publisher(topic, self._send, self.now_ns, self.src)
        return pub

    def subscribe(
        self,
        topic: str,
        msg_type: type[Message] | None = None,
        mode: str = "latest",
        on_reject: RejectHook | None = None,
        on_takeover: TakeoverHook | None = None,
    ) -> Subscription:
        sub = Subscription(
            topic, msg_type, mode, on_reject, limits=self.limits, on_takeover=on_takeover, tokens=self.tokens
        )
        self._attach(sub)
        return sub

    def send_raw(self, topic: str, data: bytes) -> None:
        """Put pre-encoded bytes on the wire (replay, fault-injection tests)."""
        self._send(topic, data)

    def node_session(self) -> Bus:
        """The session a node publishes from: this one (one process, one session), or a
        new one with its own src where one bus hosts several nodes (in-process)."""
        return self

    # -- presence (common.presence) -------------------------------------------------
    def declare_token(self, key: str):
        """Announce ``key`` (relative) while this session lives; returns a handle with undeclare()."""
        raise NotImplementedError(f"{type(self).__name__} has no presence tokens")

    def watch_tokens(self, callback: TokenCallback, pattern: str = f"{TOKEN_ROOT}/**") -> None:
        """``callback(key, alive)`` for every token matching ``pattern``: the ones alive now, then changes."""
        raise NotImplementedError(f"{type(self).__name__} has no presence tokens")

    def sync_presence(self, timeout_s: float = 1.0) -> None:  # noqa: B027 - nothing to wait for in-process
        """Wait (at most ``timeout_s`` [s]) until the tokens of the reachable nodes are known."""

    tokens: TokenBook | None = None  # what the presence tokens say of each src (None: no presence)

    def src_gone(self, src: int) -> bool:
        """True if ``src`` announced a presence token and has none now (it stopped or yielded)."""
        return self.tokens is not None and self.tokens.gone(src)

    def close(self) -> None:  # noqa: B027 - a transport with nothing to release keeps this
        """Release the transport."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TokenBook:
    """Which srcs announce presence tokens, of which roles, and which of them are gone."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._alive: dict[int, set[str]] = {}
        self._gone: set[int] = set()

    def note(self, key: str, alive: bool) -> None:
        src = token_src(key)
        if src is None:
            return
        with self._lock:
            keys = self._alive.setdefault(src, set())
            if alive:
                keys.add(key)
                self._gone.discard(src)
            else:
                keys.discard(key)
                if not keys:
                    del self._alive[src]
                    self._gone.add(src)

    def gone(self, src: int) -> bool:
        return src in self._gone

    def roles(self, src: int) -> set[str]:
        """The roles ``src`` announces now (``@node/<role>/<src>/...``), empty if none."""
        with self._lock:
            return {k.split("/")[1] for k in self._alive.get(src, ())}


__all__ = [
    "MODES",
    "TOKEN_ROOT",
    "Bus",
    "Publisher",
    "RawCallback",
    "ReceiveLimits",
    "SeqTracker",
    "Subscription",
    "TokenBook",
    "key_prefix",
    "random_src",
    "token_src",
]
