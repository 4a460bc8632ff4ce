"""The message codec: the fast decoder (msgspec) against the reference checks, random
valid messages and random garbage, the bytes on the wire, lazy arrays, the header peek.

Random messages come from each type's own JSON schema, so a field added to a type is
covered without touching this file.
"""

from __future__ import annotations

import dataclasses
import math

import jsonschema
import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import messages as M
from common import schema as S
from common.errors import MessageError
from common.messages import MESSAGE_TYPES, Message, peek_header, peek_seq

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# --- strategies ----------------------------------------------------------------------
def _from_schema(sch: dict):
    """Valid plain (msgpack-level) values for a JSON schema of ours."""
    t = sch.get("type")
    if "anyOf" in sch:  # an optional field: empty or the spec's own form
        return st.one_of(*[_from_schema(s) for s in sch["anyOf"]])
    if "enum" in sch:
        return st.sampled_from(sch["enum"])
    if t == "number":
        lo = sch.get("minimum", -1e6)
        hi = sch.get("maximum", 1e6)
        return st.floats(min_value=max(lo, -1e6), max_value=min(hi, 1e6), allow_nan=False, allow_infinity=False)
    if t == "integer":
        lo = sch.get("minimum", 0)
        hi = min(sch.get("maximum", 2**62), 2**62)
        return st.integers(min_value=lo, max_value=hi)
    if t == "boolean":
        return st.booleans()
    if t == "string" and sch.get("contentEncoding") == "base64":
        return st.binary(max_size=64)
    if t == "string":
        return st.text(max_size=min(sch.get("maxLength", 32), 32))
    if t == "array":
        n_min = sch.get("minItems", 0)
        n_max = min(sch.get("maxItems", 8), 8)
        return st.lists(_from_schema(sch["items"]), min_size=n_min, max_size=max(n_min, n_max))
    if t == "object" and "required" in sch:  # fields not required (optional) may be absent
        req = set(sch["required"])
        props = sch["properties"].items()
        return st.fixed_dictionaries(
            {k: _from_schema(v) for k, v in props if k in req},
            optional={k: _from_schema(v) for k, v in props if k not in req},
        )
    if t == "object":  # keyed records: any subset of the keys
        props = sch["properties"]
        return st.dictionaries(
            st.sampled_from(sorted(props)), _from_schema(next(iter(props.values()))), max_size=len(props)
        )
    raise AssertionError(f"no strategy for {sch}")


def fixup(cls, d: dict) -> dict:
    """Make a schema-valid dict satisfy the cross-field checks too."""
    if cls.TYPE == "DepthImage":  # data length must match the image size
        d["width"], d["height"] = 4, 2
        d["data"] = bytes(16)
    if cls.TYPE == "CollisionInfo":  # per-link fields come together or not at all
        for a in d["arms"].values():
            if len(a.get("link_d", [])) != len(a.get("link_p_co", [])):
                a.pop("link_d", None)
                a.pop("link_p_co", None)
    if cls.TYPE == "Superpixels":  # one size and label per centroid
        n = len(d["centroids"])
        d["sizes"] = (d["sizes"] + [1] * n)[:n]
        d["labels"] = (d["labels"] + [0] * n)[:n]
    if cls.TYPE == "WorldState":  # a body has sizes > 0 and an orientation
        for o in d["obstacles"]:
            o["size"] = [x if x > 0 else 0.01 for x in o["size"]]
            if sum(x * x for x in o["quat"]) < 1e-12:
                o["quat"] = [1.0, 0.0, 0.0, 0.0]
    return d


def valid_dicts(cls: type[Message]):
    sch = cls.json_schema()
    sch["properties"]["v"] = {"enum": [cls.VERSION]}
    return _from_schema(sch).map(lambda d: fixup(cls, d))


#: any msgpack value, the awkward ones included (nan, inf, bool, int64 limits, nesting)
_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.sampled_from([0, 1, -1, 2**53, 2**63 - 1, 2**63, 2**64 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 1e308, -1e308, 5e-324]),
    st.text(max_size=8),
    st.binary(max_size=8),
)
ANY = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=24,
)


def _places(x, out: list) -> list:
    """Every (container, key) inside a plain value: map entries and array items."""
    items = x.items() if isinstance(x, dict) else enumerate(x) if isinstance(x, list) else ()
    for k, v in items:
        out.append((x, k))
        _places(v, out)
    return out


def _bent(cls):
    """A valid message with a few values replaced by anything, keys dropped or added."""

    @st.composite
    def bend(draw):
        d = draw(valid_dicts(cls))
        for _ in range(draw(st.integers(1, 3))):
            where, key = draw(st.sampled_from(_places(d, [])))
            op = draw(st.sampled_from(["replace", "replace", "drop", "add"]))
            if op == "replace":
                where[key] = draw(ANY)
            elif op == "drop" and isinstance(where, dict):
                del where[key]
            elif isinstance(where, dict):
                where[draw(st.text(max_size=8))] = draw(ANY)
        return msgpack.packb(d, use_bin_type=True)

    return bend()


def _mangled(cls):
    """A valid encoding with bytes changed, cut or added."""

    @st.composite
    def mangle(draw):
        b = bytearray(msgpack.packb(draw(valid_dicts(cls)), use_bin_type=True))
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(b) - 1))
            op = draw(st.sampled_from(["set", "cut", "insert"]))
            if op == "set":
                b[i] = draw(st.integers(0, 255))
            elif op == "cut":
                del b[i:]
                if not b:
                    break
            else:
                b[i:i] = draw(st.binary(min_size=1, max_size=4))
        return bytes(b)

    return mangle()


def garbage(cls):
    return st.one_of(
        st.binary(max_size=64),
        ANY.map(lambda v: msgpack.packb(v, use_bin_type=True)),
        _bent(cls),
        _mangled(cls),
    )


# --- helpers -------------------------------------------------------------------------
def reference(cls, data: bytes):
    """What the reference checks alone make of ``data`` (a message or MessageError)."""
    try:
        d = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception:
        return None
    if not isinstance(d, dict) or d.get("v", cls.VERSION) != cls.VERSION:
        return None
    try:
        return S.decode_record(cls, d)
    except S._Invalid:
        return None


def assert_same_record(a, b) -> None:
    """Field by field: equal values, arrays of the same dtype and shape, read-only."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape, f.name
            assert not x.flags.writeable, f.name
            np.testing.assert_array_equal(x, y)
        elif isinstance(y, dict):
            assert x.keys() == y.keys(), f.name
            for k in y:
                assert_same_record(x[k], y[k])
        elif isinstance(y, tuple):
            assert isinstance(x, tuple) and len(x) == len(y), f.name
            for r, s in zip(x, y):
                assert_same_record(r, s)
        else:
            assert type(x) is type(y) and x == y, f.name


@pytest.fixture
def no_disagreement(monkeypatch):
    """Fails the test if the fast path refused anything the reference checks accept."""
    seen: set[str] = set()
    monkeypatch.setattr(M, "_DISAGREED", seen)
    yield
    assert not seen, f"the fast decoder refused valid messages of {sorted(seen)}"


# --- valid messages ------------------------------------------------------------------
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.TYPE)
def test_random_valid_messages_round_trip_through_the_fast_path(cls, no_disagreement):
    @settings(max_examples=80, **SETTINGS)
    @given(valid_dicts(cls))
    def check(d):
        data = msgpack.packb(d, use_bin_type=True)
        msg = cls.from_bytes(data)
        ref = reference(cls, data)
        assert ref is not None  # the reference checks accept it too ...
        assert_same_record(msg, ref)  # ... and decode it to the same values
        # re-encoding gives back the plain values, and the very bytes a sender writes
        assert msg.to_dict() == ref.to_dict()
        again = msg.to_bytes()
        assert again == msgpack.packb(msg.to_dict(), use_bin_type=True)
        assert_same_record(cls.from_bytes(again), msg)
        assert_same_record(cls.from_dict(d), msg)
        jsonschema.validate(msg.to_json_value(), cls.json_schema())

    check()


def _samples() -> list[Message]:
    rng = np.random.default_rng(5)
    arm = M.ArmCollision(
        p_cr=rng.uniform(-1, 1, 3), d=0.2, obstacle=True, link_d=np.full(7, 0.3), link_p_co=rng.uniform(-1, 1, (7, 3))
    )
    return [
        M.SlaveState(q=rng.uniform(-1, 1, 7), mode="hold", rho_paper=np.full(7, 0.1), src=M.SRC_MAX),
        M.MasterCommand(x_d=np.array([0.6, -0.2, 0.2]), source="keyboard"),
        M.CollisionInfo(arms={"right": arm, "left": M.ArmCollision()}),
        M.Superpixels(centroids=rng.uniform(-1, 1, (5, 3)), sizes=np.arange(5), labels=np.arange(5) % 3),
        M.DepthImage(width=4, height=3, data=bytes(24)),
        M.Learning(w_norms=np.ones(4)),
        M.WorldState(obstacles=(M.Obstacle(shape="box", size=np.ones(3) * 0.1),)),
        M.Heartbeat(node="slave", deadline_miss_ratio=0.25),
        M.Event(node="slave", kind="takeover", reason="x"),
        M.ReplayClock(recording_ns=5, rate=2.0, paused=True),
    ]


def test_valid_messages_never_reach_the_reference_checks(monkeypatch):
    """The fast path alone decodes valid messages: were it to hand them to the reference
    checks, everything would still work, only ten times slower."""
    msgs = _samples()
    assert {type(m) for m in msgs} == set(MESSAGE_TYPES)

    def forbidden(*args, **kwargs):
        raise AssertionError("reference checks used on a valid message")

    monkeypatch.setattr(S, "decode_record", forbidden)
    for m in msgs:
        back = type(m).from_bytes(m.to_bytes())
        assert back.to_dict() == m.to_dict()
        assert type(m).from_dict(m.to_dict()).to_dict() == m.to_dict()


def test_encoding_is_what_msgpack_writes():
    """to_bytes() is msgpack.packb of to_dict() byte for byte (the bus and older builds
    encode that way; recordings of deterministic runs stay identical), including the
    coercions: ints given for floats, lists given for arrays, numpy scalars."""
    m = M.SlaveState(t=1, alpha=np.float64(0.5), cmd_seq=np.int64(7), holding=np.bool_(True), q=list(range(7)))
    d = m.to_dict()
    assert type(d["t"]) is float and type(d["cmd_seq"]) is int and d["holding"] is True
    assert d["q"] == [float(i) for i in range(7)] and all(type(x) is float for x in d["q"])
    assert m.to_bytes() == msgpack.packb(d, use_bin_type=True)
    for m in _samples():
        assert m.to_bytes() == msgpack.packb(m.to_dict(), use_bin_type=True)
    # the base fields come first, in this order: the header peek relies on it
    assert list(M.SlaveState().to_dict())[:4] == ["v", "seq", "stamp_ns", "src"]


# --- garbage -------------------------------------------------------------------------
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.TYPE)
def test_random_garbage_raises_only_message_error(cls, no_disagreement):
    @settings(max_examples=150, **SETTINGS)
    @given(garbage(cls))
    def check(data):
        try:
            msg = cls.from_bytes(data)
        except MessageError as exc:
            assert exc.message_type == cls.TYPE and exc.reason
            assert reference(cls, data) is None  # refused by both
            return
        # accepted (a bent value may still be valid): by the fast path, and the reference agrees
        ref = reference(cls, data)
        assert ref is not None
        assert_same_record(msg, ref)

    check()


@pytest.mark.parametrize(
    "field,value,path,reason",
    [
        ("q", [math.nan] + [0.0] * 6, "q", "not finite"),
        ("q", [math.inf] + [0.0] * 6, "q", "not finite"),
        ("q", [0.0] * 6, "q", "wrong shape"),
        ("q", [True] + [0.0] * 6, "q", "wrong type"),
        ("q", [1e6] * 7, "q", "out of range"),
        ("t", math.inf, "t", "not finite"),
        ("t", -1.0, "t", "out of range"),
        ("alpha", True, "alpha", "wrong type"),
        ("cmd_seq", 1.0, "cmd_seq", "wrong type"),
        ("cmd_seq", -1, "cmd_seq", "out of range"),
        ("src", 2**53, "src", "out of range"),
        ("mode", "fly", "mode", "unknown value"),
        ("mode", 3, "mode", "wrong type"),
        ("rho_paper", [0.1] * 6, "rho_paper", "wrong shape"),
        ("surprise", 1, "surprise", "unknown field"),
        ("v", 2, "v", "unknown version"),
    ],
)
def test_errors_name_the_field_and_reason(field, value, path, reason):
    data = msgpack.packb({**M.SlaveState().to_dict(), field: value}, use_bin_type=True)
    with pytest.raises(MessageError) as ei:
        M.SlaveState.from_bytes(data)
    assert (ei.value.field, ei.value.reason) == (path, reason), ei.value


def test_errors_inside_nested_records_and_cross_field_checks():
    c = M.CollisionInfo(arms={"right": M.ArmCollision()}).to_dict()
    c["arms"]["right"]["links_above"] = 9
    with pytest.raises(MessageError) as ei:
        M.CollisionInfo.from_bytes(msgpack.packb(c))
    assert (ei.value.field, ei.value.reason) == ("arms.right.links_above", "out of range")
    c["arms"]["right"]["links_above"] = 0
    c["arms"]["right"]["link_d"] = [0.1] * 7  # without link_p_co
    with pytest.raises(MessageError) as ei:
        M.CollisionInfo.from_bytes(msgpack.packb(c))
    assert (ei.value.field, ei.value.reason) == ("arms.right.link_p_co", "wrong shape")
    w = M.WorldState(obstacles=(M.Obstacle(),)).to_dict()
    w["obstacles"][0]["shape"] = "cube"
    with pytest.raises(MessageError) as ei:
        M.WorldState.from_bytes(msgpack.packb(w))
    assert (ei.value.field, ei.value.reason) == ("obstacles.0.shape", "unknown value")
    s = M.Superpixels(centroids=np.zeros((2, 3)), sizes=np.array([1, 2]), labels=np.array([0])).to_dict()
    with pytest.raises(MessageError) as ei:
        M.Superpixels.from_bytes(msgpack.packb(s))
    assert (ei.value.field, ei.value.reason) == ("labels", "wrong shape")
    dimg = M.DepthImage(width=4, height=3, data=bytes(23)).to_dict()
    with pytest.raises(MessageError) as ei:
        M.DepthImage.from_bytes(msgpack.packb(dimg, use_bin_type=True))
    assert (ei.value.field, ei.value.reason) == ("data", "wrong shape")


def _same_verdict(cls, data: bytes) -> None:
    """``check_bytes`` (the recorder's validation) says what ``from_bytes`` says of ``data``."""
    try:
        msg = cls.from_bytes(data)
    except MessageError as exc:
        with pytest.raises(MessageError) as got:
            cls.check_bytes(data)
        assert (got.value.message_type, got.value.field, str(got.value)) == (exc.message_type, exc.field, str(exc))
        return
    assert cls.check_bytes(data) == (msg.src, msg.seq, msg.stamp_ns)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.TYPE)
def test_check_bytes_accepts_and_refuses_what_from_bytes_does(cls, no_disagreement):
    valid = valid_dicts(cls).map(lambda d: msgpack.packb(d, use_bin_type=True))

    @settings(max_examples=150, **SETTINGS)
    @given(st.one_of(valid, garbage(cls)))
    def check(data):
        _same_verdict(cls, data)

    check()


def test_check_bytes_runs_the_cross_field_and_nested_checks():
    rho = {**M.SlaveState().to_dict(), "rho_paper": [0.1] * 3}  # an optional vector's length (wire_ok)
    s = M.Superpixels(centroids=np.zeros((2, 3)), sizes=np.array([1, 2]), labels=np.array([0])).to_dict()
    w = M.WorldState(obstacles=(M.Obstacle(size=np.array([0.1, 0, 0])),)).to_dict()
    w["obstacles"][0]["quat"] = [0.0] * 4  # a nested record's own check
    for cls, d in ((M.SlaveState, rho), (M.Superpixels, s), (M.WorldState, w)):
        data = msgpack.packb(d, use_bin_type=True)
        with pytest.raises(MessageError):
            cls.check_bytes(data)
        _same_verdict(cls, data)


def test_integer_arrays_beyond_int64_are_out_of_range():
    """Once an OverflowError from numpy escaped here: a crash on a receive path."""
    for field in ("sizes", "labels"):
        d = M.Superpixels().to_dict()
        d.update(centroids=[[0.0, 0.0, 0.0]], sizes=[1], labels=[0])
        d[field] = [2**64 - 1]
        with pytest.raises(MessageError) as ei:
            M.Superpixels.from_bytes(msgpack.packb(d))
        assert (ei.value.field, ei.value.reason) == (field, "out of range")


def test_input_that_is_not_bytes():
    for bad in (None, "text", 3, [1, 2]):
        with pytest.raises(MessageError) as ei:
            M.SlaveState.from_bytes(bad)
        assert ei.value.reason == "wrong type"
    b = M.SlaveState(t=2.0).to_bytes()
    assert M.SlaveState.from_bytes(bytearray(b)).t == 2.0
    assert M.SlaveState.from_bytes(memoryview(b)).t == 2.0


# --- lazy arrays -----------------------------------------------------------------------
def test_decoded_arrays_are_built_on_first_read_and_kept():
    q = np.linspace(-1, 1, 7)
    msg = M.SlaveState.from_bytes(M.SlaveState(q=q, x_e=np.ones(3)).to_bytes())
    assert "q" not in vars(msg)  # not built yet
    a = msg.q
    assert a is msg.q  # built once
    np.testing.assert_array_equal(a, q)
    assert a.dtype == np.float64 and not a.flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.q = np.zeros(7)
    # the dataclass tools see the values, not the wire lists
    assert [f.name for f in dataclasses.fields(msg)][:4] == ["v", "seq", "stamp_ns", "src"]
    r = dataclasses.replace(msg, seq=9)
    assert r.seq == 9 and np.array_equal(r.x_e, np.ones(3)) and r.x_e.shape == (3,)
    s = msg.stamped(3, 4, src=5)
    assert (s.seq, s.stamp_ns, s.src, msg.seq) == (3, 4, 5, 0)
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.x_e, np.ones(3))
    assert "array([" in repr(msg)


def test_constructed_messages_keep_what_they_were_given():
    q = np.arange(7.0)
    m = M.SlaveState(q=q)
    assert m.q is q and q.flags.writeable  # no copy, the caller's array untouched
    assert M.SlaveState().q is not M.SlaveState().q  # defaults are not shared


# --- header peek ---------------------------------------------------------------------
ids = st.tuples(st.integers(0, M.SRC_MAX), st.integers(0, 2**63 - 1), st.integers(0, 2**63 - 1))  # (src, seq, stamp_ns)


HEADER_MAX = 54  # map32 header, v as uint16 and the rest uint64: the longest header


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(range(len(MESSAGE_TYPES))), ids)
def test_peek_header_reads_what_the_encoder_wrote(i, h):
    src, seq, stamp = h
    msg = _samples()[i].stamped(seq, stamp, src=src)
    data = msg.to_bytes()
    assert peek_header(data) == (src, seq, stamp)
    assert peek_seq(data) == (seq, stamp)
    assert peek_header(data[:HEADER_MAX]) == (src, seq, stamp)  # the header alone is enough
    assert peek_header(data[:20]) is None  # a cut inside the header
    d = msg.to_dict()
    other = msgpack.packb(dict(reversed(d.items())), use_bin_type=True)  # another encoder's order
    assert peek_header(other) == (src, seq, stamp)
    del d["src"]  # a sender from before src existed
    assert peek_header(msgpack.packb(d)) == (0, seq, stamp)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(st.one_of(st.binary(max_size=64), ANY.map(msgpack.packb), _mangled(M.SlaveState)))
def test_peek_header_on_garbage_is_none_or_a_valid_header(data):
    h = peek_header(data)
    assert h is None or (
        all(type(x) is int for x in h) and 0 <= h[0] <= M.SRC_MAX and 0 <= h[1] < 2**63 and 0 <= h[2] < 2**63
    )


def test_peek_header_refuses_impossible_headers():
    base = M.MasterCommand().to_dict()
    for bad in ({"seq": -1}, {"seq": True}, {"stamp_ns": 1.5}, {"src": 2**53}, {"seq": 2**64 - 1}):
        assert peek_header(msgpack.packb({**base, **bad})) is None, bad
    assert peek_header(msgpack.packb({"v": 1})) is None
    assert peek_header(b"") is None and peek_header(None) is None  # type: ignore[arg-type]
