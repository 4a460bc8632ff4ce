"""Every message telerobot sends, as frozen dataclasses encoded with msgpack.

Topics are relative to ``telerobot/<robot>/`` (docs/ARCHITECTURE.md, Topics and
messages). All quantities are SI in the robot base frame unless a field says otherwise.
Each message carries ``v`` (schema version), ``seq`` (per publisher, +1 per message),
``stamp_ns`` (sender clock) and ``src`` (publisher instance), written first, in this
order, so that :func:`peek_header` reads them without decoding the rest.

``Message.from_bytes`` validates type, shape, finiteness and ranges and raises
:class:`common.errors.MessageError` (field + reason) on any problem, never another
exception; it costs about what ``msgpack.unpackb`` of the same bytes costs (msgspec,
see common/schema.py), and decoded arrays are built when first read. ``to_bytes`` does
not validate: receivers do.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
import msgspec
import numpy as np

from common import schema as S
from common.errors import MessageError
from common.robot_model import ARMS

NO_OBSTACLE_DISTANCE_M = 10.0  # [m] the distance reported when no obstacle is seen
NODES = ("master", "perception", "slave", "recorder", "view", "replay", "launcher")
SRC_MAX = 2**53 - 1  # publisher ids are exact in JSON (IEEE double) readers
_POS = 1e3  # [m] bound on any position: far beyond any robot workspace, catches garbage
_VEL = 1e3  # [m/s] or [rad/s]
_TAU = 1e4  # [N m]

log = logging.getLogger(__name__)
_ENCODE = msgspec.msgpack.Encoder().encode  # the same bytes as msgpack.packb(use_bin_type=True)
_DISAGREED: set[str] = set()
_REFUSED = (msgspec.MsgspecError, S._Refused, TypeError)  # TypeError: not bytes at all


def F(spec: S.Spec, default: Any = None):
    """A dataclass field with a spec; ``default`` is for construction convenience only."""
    if default is None:
        return field(metadata={"spec": spec})
    if isinstance(default, (list, dict, np.ndarray)):
        return field(default_factory=lambda: default.copy(), metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Message:
    """Base of every message: version, sequence number, send stamp and publisher instance.

    ``src`` names the publisher instance (one random id per bus session, drawn when it
    opens; 0 = unknown, e.g. a hand-built message): receivers keep ``seq`` order,
    staleness and gaps per (topic, src), so a restarted or second publisher is a new
    ``src``, never a step back in one sequence. Ids stay below 2**53 so JSON readers
    (Foxglove, JavaScript) keep them exact.
    """

    TYPE: ClassVar[str] = "Message"
    VERSION: ClassVar[int] = 1
    _plan: ClassVar[S.Plan]  # the compiled codec (schema.compile_record)

    v: int = F(S.i64(1, 1000, "schema version"), 1)
    seq: int = F(S.i64(0, 2**63 - 1, "per-publisher sequence number"), 0)
    stamp_ns: int = F(S.i64(0, 2**63 - 1, "sender clock [ns]"), 0)
    src: int = F(S.i64(0, SRC_MAX, "publisher instance id (random per bus session), 0 = unknown"), 0)

    # -- codec -------------------------------------------------------------------
    def to_dict(self) -> dict:
        return S.encode_record(self)

    def to_bytes(self) -> bytes:
        return _ENCODE(S.encode_record(self))

    @classmethod
    def from_dict(cls, d: Any):
        plan = cls._plan
        try:
            w: Any = msgspec.convert(d, plan.wire, strict=True)
            if w.v == cls.VERSION:
                return plan.build(w)
        except _REFUSED:
            pass
        return cls._explain_dict(d)

    @classmethod
    def from_bytes(cls, data: bytes):
        # the fast path: msgspec decodes and checks types and bounds in C, arrays stay
        # lists until read; anything it refuses goes to the reference checks, which name it
        plan = cls._plan
        try:
            w = plan.decode(data)
            if w.v == cls.VERSION:
                return plan.build(w)
        except _REFUSED:
            pass
        return cls._explain_bytes(data)

    @classmethod
    def check_bytes(cls, data: bytes) -> tuple[int, int, int]:
        """``(src, seq, stamp_ns)`` of a payload :meth:`from_bytes` accepts, without building
        the message; the same :class:`MessageError` where it refuses (the recorder)."""
        plan = cls._plan
        try:
            w = plan.decode(data)
            if w.v == cls.VERSION:
                plan.check(w)
                return w.src, w.seq, w.stamp_ns
        except _REFUSED:
            pass
        msg = cls._explain_bytes(data)
        return msg.src, msg.seq, msg.stamp_ns

    @classmethod
    def _explain_bytes(cls, data: Any):
        """The reference path: raises the MessageError that says what is wrong with ``data``."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise MessageError(cls.TYPE, "", "wrong type", f"expected bytes, got {type(data).__name__}")
        try:
            d = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=True)
        except Exception as exc:  # msgpack raises several unrelated types on garbage
            reason = (
                "truncated" if isinstance(exc, (ValueError,)) and "incomplete" in str(exc).lower() else "not msgpack"
            )
            raise MessageError(cls.TYPE, "", reason, str(exc)[:120]) from None
        if not isinstance(d, dict):
            raise MessageError(cls.TYPE, "", "wrong type", f"expected a map, got {type(d).__name__}")
        return cls._explain_dict(d)

    @classmethod
    def _explain_dict(cls, d: Any):
        if isinstance(d, dict) and "v" in d and d["v"] != cls.VERSION:
            raise MessageError(
                cls.TYPE, "v", "unknown version", f"got {d['v']!r}, this build reads version {cls.VERSION}"
            )
        try:
            msg = S.decode_record(cls, d)
        except S._Invalid as exc:
            raise S.wrap_invalid(cls.TYPE, exc) from None
        # the fast path refused what the reference accepts: a disagreement between the two
        # (tests/common/test_codec.py looks for them); the reference decides
        if cls.TYPE not in _DISAGREED:
            _DISAGREED.add(cls.TYPE)
            log.warning("%s: the fast decoder refused a message the reference checks accept", cls.TYPE)
        return msg

    @classmethod
    def json_schema(cls) -> dict:
        sch = S.json_schema(cls)
        sch["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        sch["title"] = cls.TYPE
        return sch

    @classmethod
    def json_schema_text(cls) -> str:
        return json.dumps(cls.json_schema(), sort_keys=True)

    def to_json_value(self) -> dict:
        return S.to_json_value(self)

    def stamped(self, seq: int, stamp_ns: int, src: int | None = None):
        """This message with a new ``seq`` and ``stamp_ns`` (and ``src`` if given)."""
        if src is None:
            return S.copy_with(self, seq=seq, stamp_ns=stamp_ns)
        return S.copy_with(self, seq=seq, stamp_ns=stamp_ns, src=src)


# --- master ---------------------------------------------------------------------
@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class MasterCommand(Message):
    """Operator command: device tip and mapped end-effector target."""

    TYPE: ClassVar[str] = "MasterCommand"
    x_m: np.ndarray = F(S.vec(3, -1e4, 1e4, "device tip [mm]"), np.zeros(3))
    x_d: np.ndarray = F(S.vec(3, -_POS, _POS, "desired end-effector position [m]"), np.zeros(3))
    xdot_d: np.ndarray = F(S.vec(3, -_VEL, _VEL, "desired end-effector velocity [m/s]"), np.zeros(3))
    source: str = F(S.string(max_len=64, desc="input device (scripted, keyboard, file, ...)"), "scripted")
    enabled: bool = F(S.boolean("operator enable (deadman)"), True)
    clamped: bool = F(S.boolean("x_d was clamped to the reachable workspace"), False)


# --- perception -----------------------------------------------------------------
@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class ArmCollision:
    """Closest robot/obstacle point pair for one arm.

    Optionally also per link (``link_d``, ``link_p_co``; both empty = not sent, as by
    senders older than these fields): for link j = 1..7 (numbered like ``links_above``:
    segment joint point j-1 -> j, 7 = wrist, gripper and payload) at index j-1, the
    distance from its surface to the closest obstacle point over all obstacles and that
    point; NO_OBSTACLE_DISTANCE_M (and the point 0) where the link has none. With two
    obstacles at once the main pair names only one of them: these let the slave avoid
    the other with the links it is near (``slave.kinematic.other_links``, ``other_links.enabled``).
    """

    N_LINKS: ClassVar[int] = 7
    p_cr: np.ndarray = F(S.vec(3, -_POS, _POS, "collision point on the robot [m]"), np.zeros(3))
    p_co: np.ndarray = F(S.vec(3, -_POS, _POS, "collision point on the obstacle [m]"), np.zeros(3))
    d: float = F(S.f64(0.0, _POS, "distance between them [m]"), NO_OBSTACLE_DISTANCE_M)
    links_above: int = F(S.i64(0, 7, "number of joints above p_cr (l of the paper)"), 0)
    obstacle: bool = F(S.boolean("an obstacle is seen"), False)
    link_d: np.ndarray = F(
        S.optional(
            S.vec(
                7,
                0.0,
                _POS,
                "per link 1..7: distance to its closest obstacle point [m], NO_OBSTACLE_DISTANCE_M for none",
            ),
            np.zeros(0),
        ),
        np.zeros(0),
    )
    link_p_co: np.ndarray = F(
        S.optional(
            S.mat(3, 7, -_POS, _POS, "per link 1..7: its closest obstacle point [m]", min_rows=7), np.zeros((0, 3))
        ),
        np.zeros((0, 3)),
    )

    @property
    def has_links(self) -> bool:
        """Per-link data present (``link_d``, ``link_p_co``)."""
        return len(self.link_d) == self.N_LINKS

    @staticmethod
    def _links_together(r: Any) -> tuple[str, str, str] | None:
        nd, npc = len(r.link_d), len(r.link_p_co)
        if nd != npc:
            return (
                "link_p_co",
                "wrong shape",
                f"link_d has {nd} values, link_p_co {npc} rows (need both 7 or both absent)",
            )
        return None

    CHECKS: ClassVar[tuple] = (_links_together,)  # link_d and link_p_co come together or not at all


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class CollisionInfo(Message):
    """Per-arm collision points from perception."""

    TYPE: ClassVar[str] = "CollisionInfo"
    frame_stamp_ns: int = F(S.i64(0, 2**63 - 1, "capture time of the depth frame [ns]"), 0)
    arms: dict = F(S.keyed(ArmCollision, ARMS), {})


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Superpixels(Message):
    """k-means superpixels of the cloud (robot frame) with their labels."""

    TYPE: ClassVar[str] = "Superpixels"
    LABELS: ClassVar[tuple[str, ...]] = ("background", "robot", "obstacle")
    frame_stamp_ns: int = F(S.i64(0, 2**63 - 1, "capture time [ns]"), 0)
    centroids: np.ndarray = F(S.mat(3, 100_000, -_POS, _POS, "centroids [m]"), np.zeros((0, 3)))
    sizes: np.ndarray = F(S.ivec(100_000, 0, None, "points per superpixel"), np.zeros(0, dtype=np.int64))
    labels: np.ndarray = F(S.ivec(100_000, 0, 2, "0 background, 1 robot, 2 obstacle"), np.zeros(0, dtype=np.int64))

    @staticmethod
    def _one_per_centroid(r: Any) -> tuple[str, str, str] | None:
        n = len(r.centroids)
        if len(r.sizes) != n or len(r.labels) != n:
            return "labels", "wrong shape", f"{n} centroids, {len(r.sizes)} sizes, {len(r.labels)} labels"
        return None

    CHECKS: ClassVar[tuple] = (_one_per_centroid,)


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class DepthImage(Message):
    """A depth frame, uint16 little-endian millimetres, row-major."""

    TYPE: ClassVar[str] = "DepthImage"
    frame_stamp_ns: int = F(S.i64(0, 2**63 - 1, "capture time [ns]"), 0)
    width: int = F(S.i64(1, 4096), 320)
    height: int = F(S.i64(1, 4096), 240)
    fx: float = F(S.f64(1e-3, 1e6, "focal length [px]"), 1.0)
    fy: float = F(S.f64(1e-3, 1e6, "focal length [px]"), 1.0)
    cx: float = F(S.f64(-1e5, 1e5, "principal point [px]"), 0.0)
    cy: float = F(S.f64(-1e5, 1e5, "principal point [px]"), 0.0)
    data: bytes = F(S.raw(4096 * 4096 * 2, "uint16 LE depth [mm], 0 = invalid"), b"")

    @staticmethod
    def _size_matches(r: Any) -> tuple[str, str, str] | None:
        if len(r.data) != r.width * r.height * 2:
            return "data", "wrong shape", f"{len(r.data)} bytes for {r.width}x{r.height} uint16"
        return None

    CHECKS: ClassVar[tuple] = (_size_matches,)

    def image(self) -> np.ndarray:
        return np.frombuffer(self.data, dtype="<u2").reshape(self.height, self.width)


# --- slave ----------------------------------------------------------------------
#: SlaveState.mode: "follow" tracks master/command; "resume" approaches the operator's
#: target at the resume speed (after a hold or at start); "hold" is the watchdog's hold of
#: the last target (stale inputs); "disabled": the operator's enable (deadman) is off;
#: "idle": the slave's scenario takes no master/command at all (its own input).
SLAVE_MODES = ("follow", "resume", "hold", "disabled", "idle")


def _v7(desc: str, bound: float = _VEL) -> Any:
    return F(S.vec(7, -bound, bound, desc), np.zeros(7))


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class SlaveState(Message):
    """Slave controller state, one per control tick (or per decimation)."""

    TYPE: ClassVar[str] = "SlaveState"
    t: float = F(S.f64(0.0, None, "sim/controller time [s]"), 0.0)
    q: np.ndarray = _v7("joint angles [rad]", 100.0)
    dq: np.ndarray = _v7("joint velocities [rad/s]")
    tau: np.ndarray = _v7("commanded torque [N m]", _TAU)
    q_d: np.ndarray = _v7("reference joint angles theta_d [rad]", 100.0)
    dq_d: np.ndarray = _v7("reference joint velocities [rad/s]")
    e_theta: np.ndarray = _v7("joint error theta - theta_d [rad]", 100.0)
    rho: np.ndarray = F(S.vec(7, 0.0, 100.0, "performance envelope rho_i(t) per joint [rad], 0 = none"), np.zeros(7))
    q_p: np.ndarray = _v7("parallel-system posture theta_r [rad]", 100.0)
    x_e: np.ndarray = F(S.vec(3, -_POS, _POS, "end-effector position [m]"), np.zeros(3))
    x_d: np.ndarray = F(S.vec(3, -_POS, _POS, "end-effector target [m]"), np.zeros(3))
    alpha: float = F(S.f64(0.0, 1.0, "avoidance/restoration blend (20)"), 0.0)
    d: float = F(S.f64(0.0, _POS, "estimated obstacle distance [m]"), NO_OBSTACLE_DISTANCE_M)
    cmd_seq: int = F(S.i64(0, 2**63 - 1, "seq of the command in use"), 0)
    collision_seq: int = F(S.i64(0, 2**63 - 1, "seq of the collision info in use"), 0)
    holding: bool = F(S.boolean("holding the last target (watchdog)"), False)
    stale_command: bool = F(S.boolean(), False)
    stale_perception: bool = F(S.boolean(), False)
    saturated: bool = F(S.boolean("a torque hit its effort limit"), False)
    mode: str = F(S.string(SLAVE_MODES, desc="what the slave does with master/command (SLAVE_MODES)"), "follow")
    rho_paper: np.ndarray = F(
        S.optional(
            S.vec(7, 0.0, 100.0, "the paper's envelope rho(t) (28) per joint [rad]; rho is the declared one"),
            np.zeros(0),
        ),
        np.zeros(0),
    )


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Learning(Message):
    """Neural-network telemetry (paper Figs. 12, 15)."""

    TYPE: ClassVar[str] = "Learning"
    t: float = F(S.f64(0.0, None, "[s]"), 0.0)
    tau_nn: np.ndarray = _v7("T_NN compensation torque [N m]", _TAU)
    w_g_col_norms: np.ndarray = F(S.vec(7, 0.0, None, "norm of each column of W_G"), np.zeros(7))
    w_norms: np.ndarray = F(S.vec(4, 0.0, None, "Frobenius norms of W_M, W_C, W_G, W_f"), np.zeros(4))


# --- world (sim ground truth) -----------------------------------------------------
@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Obstacle:
    """One obstacle: MuJoCo-style size (box half-sizes; sphere radius; capsule radius, half-length)."""

    name: str = F(S.string(max_len=64), "obstacle")
    shape: str = F(S.string(("box", "sphere", "capsule")), "sphere")
    size: np.ndarray = F(S.vec(3, 0.0, 100.0, "[m]"), np.zeros(3))
    pos: np.ndarray = F(S.vec(3, -_POS, _POS, "[m]"), np.zeros(3))
    quat: np.ndarray = F(S.vec(4, -1.0, 1.0, "orientation wxyz"), np.array([1.0, 0.0, 0.0, 0.0]))

    SIZES_USED: ClassVar[dict[str, int]] = {"sphere": 1, "capsule": 2, "box": 3}

    @staticmethod
    def _proper(r: Any) -> tuple[str, str, str] | None:
        # MuJoCo refuses a zero-size geom (a perception process died on one) and a zero
        # quaternion has no orientation: neither describes a body
        used = Obstacle.SIZES_USED.get(r.shape, 3)
        if min(r.size[:used]) <= 0.0:
            return "size", "degenerate", f"a {r.shape} needs its first {used} sizes > 0 m, got {list(r.size)}"
        if r.quat[0] ** 2 + r.quat[1] ** 2 + r.quat[2] ** 2 + r.quat[3] ** 2 < 1e-12:
            return "quat", "degenerate", "a zero quaternion has no orientation"
        return None

    CHECKS: ClassVar[tuple] = (_proper,)


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class WorldState(Message):
    """Simulator ground truth: what the synthetic sensor and the viewer need."""

    TYPE: ClassVar[str] = "WorldState"
    t: float = F(S.f64(0.0, None, "[s]"), 0.0)
    q_right: np.ndarray = _v7("right arm joint angles [rad]", 100.0)
    q_left: np.ndarray = _v7("left arm joint angles [rad]", 100.0)
    obstacles: tuple = F(S.records(Obstacle, 64), ())
    payload_kg: float = F(S.f64(0.0, 1000.0, "payload mass [kg]"), 0.0)
    min_distance: float = F(S.f64(0.0, _POS, "true arm-obstacle distance now [m]"), NO_OBSTACLE_DISTANCE_M)
    min_distance_window: float = F(
        S.f64(0.0, _POS, "min true distance since the last world/state [m]"), NO_OBSTACLE_DISTANCE_M
    )
    contacts_total: int = F(S.i64(0, None, "sim steps with arm-obstacle contact so far"), 0)


# --- every node -------------------------------------------------------------------
@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Heartbeat(Message):
    """Liveness and identity of a node, 2 Hz."""

    TYPE: ClassVar[str] = "Heartbeat"
    node: str = F(S.string(max_len=64), "")
    pid: int = F(S.i64(0, 2**31), 0)
    version: str = F(S.string(max_len=64), "")
    config_digest: str = F(S.string(max_len=128), "")
    tick_jitter_p50_us: float = F(S.f64(0.0, None), 0.0)
    tick_jitter_p99_us: float = F(S.f64(0.0, None), 0.0)
    overruns: int = F(S.i64(0, None), 0)
    deadline_miss_ratio: float = F(S.f64(0.0, 1.0, "ticks started over a period late, since the last heartbeat"), 0.0)


EVENT_KINDS = (
    "start",
    "stop",
    "hold",
    "resume",
    "rejected",
    "mode",
    "info",
    "warning",
    "error",
    "clamp",  # the slave's own envelope limited the target (position, speed, acceleration)
    "relax",  # the declared performance envelope was relaxed (actuator saturation)
    "deadline",  # a process missed more than its share of deadlines over a window
    "takeover",  # a second publisher of a role took over (or was refused)
)


@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class Event(Message):
    """Something happened: start/stop, watchdog hold/resume, a rejected message, ..."""

    TYPE: ClassVar[str] = "Event"
    node: str = F(S.string(max_len=64), "")
    kind: str = F(S.string(EVENT_KINDS), "info")
    reason: str = F(S.string(max_len=256), "")
    detail: str = F(S.string(max_len=4096), "")


# --- replay ------------------------------------------------------------------------
@S.compile_record
@dataclass(frozen=True, kw_only=True, eq=False)
class ReplayClock(Message):
    """The recording time a replay is playing, so consumers show recording time."""

    TYPE: ClassVar[str] = "ReplayClock"
    recording_ns: int = F(S.i64(0, 2**63 - 1, "log time in the recording now being played [ns]"), 0)
    rate: float = F(S.f64(0.0, 1e6, "playback rate (1 = real time)"), 1.0)
    paused: bool = F(S.boolean(), False)
    pass_index: int = F(S.i64(0, None, "loop pass, 0 = first"), 0)


# --- topic registry ---------------------------------------------------------------
TOPIC_TYPES: dict[str, type[Message]] = {
    "master/command": MasterCommand,
    "perception/collision": CollisionInfo,
    "perception/superpixels": Superpixels,
    "perception/depth": DepthImage,
    "slave/state": SlaveState,
    "slave/learning": Learning,
    "world/state": WorldState,
    "replay/clock": ReplayClock,
}
MESSAGE_TYPES: tuple[type[Message], ...] = (
    MasterCommand,
    CollisionInfo,
    Superpixels,
    DepthImage,
    SlaveState,
    Learning,
    WorldState,
    Heartbeat,
    Event,
    ReplayClock,
)


def type_for_topic(topic: str) -> type[Message]:
    """The message type carried on a relative topic; raises MessageError if unknown."""
    t = TOPIC_TYPES.get(topic)
    if t is not None:
        return t
    node, _, kind = topic.rpartition("/")
    if node and "/" not in node:
        if kind == "heartbeat":
            return Heartbeat
        if kind == "event":
            return Event
    raise MessageError(
        "topic", topic, "unknown topic", "known: " + ", ".join(sorted(TOPIC_TYPES)) + ", <node>/heartbeat, <node>/event"
    )


# --- header peek (receive path) -----------------------------------------------------
_U = rb"([\x00-\x7f]|\xcc.|\xcd..|\xce....|\xcf.{8})"  # a msgpack unsigned integer
#: what our encoder writes first: a map header, then v, seq, stamp_ns and src (the base
#: fields, in declaration order). Senders from before ``src`` existed go on with another
#: key; anything else (a cut, another 3-letter key) is left to the full scan.
_HEADER = re.compile(
    rb"(?:[\x80-\x8f]|\xde..|\xdf....)\xa1v"
    + _U
    + rb"\xa3seq"
    + _U
    + rb"\xa8stamp_ns"
    + _U
    + rb"(?:\xa3src"
    + _U
    + rb"|(?=[^\xa3]))",
    re.S,
)
_I64_MAX = 2**63 - 1


class _Header(msgspec.Struct):
    seq: int
    stamp_ns: int
    src: int = 0


_HEADER_ANY = msgspec.msgpack.Decoder(_Header)  # any other layout: a scan in C, unknown fields skipped


def _uint(b: bytes) -> int:
    return b[0] if len(b) == 1 else int.from_bytes(b[1:], "big")


def peek_header(data: bytes) -> tuple[int, int, int] | None:
    """``(src, seq, stamp_ns)`` of an encoded message without decoding it, or None if
    they cannot be read (the payload is then unreadable: decoding would refuse it too).

    For the receive path (order and flood rejection per publisher before any decoding):
    on what our encoder writes it reads the first few bytes only (about a microsecond,
    whatever the size of the message). Nothing else of the message is checked; ``src``
    is 0 where the message has none (an older sender).
    """
    try:
        m = _HEADER.match(data)
        if m is not None:
            _, seq_b, stamp_b, src_b = m.groups()
            seq, stamp, src = _uint(seq_b), _uint(stamp_b), (_uint(src_b) if src_b else 0)
        else:
            h = _HEADER_ANY.decode(data)
            seq, stamp, src = h.seq, h.stamp_ns, h.src
    except (msgspec.MsgspecError, TypeError):  # garbage, or not bytes at all
        return None
    if 0 <= seq <= _I64_MAX and 0 <= stamp <= _I64_MAX and 0 <= src <= SRC_MAX:
        return src, seq, stamp
    return None


def peek_seq(data: bytes) -> tuple[int, int] | None:
    """``(seq, stamp_ns)`` of an encoded message without decoding it, or None (see
    :func:`peek_header`)."""
    h = peek_header(data)
    return None if h is None else (h[1], h[2])
