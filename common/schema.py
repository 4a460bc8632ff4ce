"""Field specifications for message dataclasses: fast decoding, errors, encoding, JSON schema.

A message field declares its spec in the dataclass metadata (``spec(...)``). One spec
drives everything a field needs, so none of it can drift apart:

- ``wire``: the msgspec type of the field, with its bounds. :func:`compile_record` builds
  one ``msgspec.Struct`` per record from these and msgspec decodes and validates msgpack
  straight into it, in C (why msgspec: docs/decisions.md, Messages). Arrays stay plain
  lists until a consumer reads them (``lazy``): the recorder validates every message and
  reads none of its arrays.
- ``decode``: the reference check in Python, which names what is wrong. It runs only when
  the fast path refuses something, to raise the same :class:`common.errors.MessageError`
  (field path, reason word, detail) it always did; a test checks that both agree.
- ``encode`` to plain msgpack values, and ``schema``: the JSON schema (MCAP channels,
  ``telerobot export``).

Every failure raises :class:`common.errors.MessageError` naming the field and a short
reason; decoding never raises anything else.
"""

from __future__ import annotations

import base64
import itertools
import math
import operator
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Annotated, Any, Literal, TypeVar, cast, get_args

import msgspec
import numpy as np

from common.errors import MessageError

_F64_MAX = sys.float_info.max  # bounds every float: msgspec rejects nan (any bound) and +-inf (this one)
_I64 = (-(2**63), 2**63 - 1)  # integer arrays become int64 ndarrays
T = TypeVar("T")


class _Invalid(Exception):
    """Internal: raised by a spec with a reason; turned into MessageError by the caller."""

    def __init__(self, reason: str, detail: str = "", sub: str = "") -> None:
        super().__init__(reason)
        self.reason = reason
        self.detail = detail
        self.sub = sub  # path below the field (e.g. "right.d")


class _Refused(Exception):
    """Internal: the fast path refuses a record; the reference checks say why."""


@dataclass(frozen=True)
class Spec:
    """How one field is decoded, encoded and described."""

    decode: Callable[[Any], Any]  # reference: plain value -> field value, or _Invalid
    encode: Callable[[Any], Any]  # field value -> plain msgpack value
    schema: dict  # JSON schema of the field
    wire: Any  # msgspec type: what the fast decoder accepts
    load: Callable[[Any], Any] | None = None  # wire value -> field value (None: the same)
    lazy: bool = False  # ``load`` on first attribute access instead of at decode (arrays)
    wire_ok: Callable[[Any], bool] | None = None  # what a msgspec type cannot say (optional lengths)
    optional: bool = False  # may be absent (-> the dataclass default); not encoded when empty
    vec_len: int = 0  # a float vector of exactly this many values (loaded with its record's others)


def _num(x: Any) -> float:
    # bool is an int subclass in Python; a bool where a number is expected is a type error
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise _Invalid("wrong type", f"expected number, got {type(x).__name__}")
    v = float(x)
    if not math.isfinite(v):
        raise _Invalid("not finite")
    return v


def _range_check(v: float, lo: float | None, hi: float | None) -> None:
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _Invalid("out of range", f"{v!r} not in [{lo}, {hi}]")


def _number_schema(kind: str, lo: float | None, hi: float | None, desc: str = "") -> dict:
    sch: dict = {"type": kind}
    if lo is not None:
        sch["minimum"] = lo
    if hi is not None:
        sch["maximum"] = hi
    if desc:
        sch["description"] = desc
    return sch


def _wire_float(lo: float | None, hi: float | None) -> Any:
    # always both bounds: the comparisons are what reject nan and +-inf
    return Annotated[
        float, msgspec.Meta(ge=-_F64_MAX if lo is None else float(lo), le=_F64_MAX if hi is None else float(hi))
    ]


def _wire_int(lo: int | None, hi: int | None) -> Any:
    return int if lo is None and hi is None else Annotated[int, msgspec.Meta(ge=lo, le=hi)]


def _wire_list(item: Any, min_len: int = 0, max_len: int | None = None) -> Any:
    if not min_len and max_len is None:
        return list[item]
    return _annotated(list[item], msgspec.Meta(min_length=min_len or None, max_length=max_len))


# The wire types are built from values at run time, which static type checkers cannot follow
def _annotated(tp: Any, meta: msgspec.Meta) -> Any:
    return Annotated[tp, meta]


def _literal(values: tuple[str, ...]) -> Any:
    return Literal[values]


def f64(lo: float | None = None, hi: float | None = None, desc: str = "") -> Spec:
    """A finite float, optionally within [lo, hi]."""

    def decode(x: Any) -> float:
        v = _num(x)
        _range_check(v, lo, hi)
        return v

    return Spec(decode, float, _number_schema("number", lo, hi, desc), _wire_float(lo, hi))


def i64(lo: int | None = 0, hi: int | None = 2**63 - 1, desc: str = "") -> Spec:
    """An integer (not a bool), optionally within [lo, hi]."""

    def decode(x: Any) -> int:
        if isinstance(x, bool) or not isinstance(x, int):
            raise _Invalid("wrong type", f"expected integer, got {type(x).__name__}")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise _Invalid("out of range", f"{x} not in [{lo}, {hi}]")
        return x

    return Spec(decode, int, _number_schema("integer", lo, hi, desc), _wire_int(lo, hi))


def boolean(desc: str = "") -> Spec:
    def decode(x: Any) -> bool:
        if not isinstance(x, bool):
            raise _Invalid("wrong type", f"expected bool, got {type(x).__name__}")
        return x

    sch: dict = {"type": "boolean"}
    if desc:
        sch["description"] = desc
    return Spec(decode, bool, sch, bool)


def string(choices: tuple[str, ...] | None = None, max_len: int = 1024, desc: str = "") -> Spec:
    def decode(x: Any) -> str:
        if not isinstance(x, str):
            raise _Invalid("wrong type", f"expected string, got {type(x).__name__}")
        if len(x) > max_len:
            raise _Invalid("too long", f"{len(x)} > {max_len} characters")
        if choices is not None and x not in choices:
            raise _Invalid("unknown value", f"{x!r} not one of {', '.join(choices)}")
        return x

    sch: dict = {"type": "string", "maxLength": max_len}
    if choices is not None:
        sch["enum"] = list(choices)
    if desc:
        sch["description"] = desc
    if choices is not None:
        wire: Any = _literal(tuple(c for c in choices if len(c) <= max_len))
    else:
        wire = Annotated[str, msgspec.Meta(max_length=max_len)]
    return Spec(decode, str, sch, wire)


_NUMTYPES = frozenset((float, int))


def _float_array(x: Any, shape_desc: str) -> np.ndarray:
    if not isinstance(x, (list, tuple)):
        raise _Invalid("wrong type", f"expected list ({shape_desc}), got {type(x).__name__}")
    # np.array would silently convert bools and numeric strings: check element types first
    if x and type(x[0]) in (list, tuple):
        ok = all(_NUMTYPES.issuperset(map(type, row)) for row in x)
    else:
        ok = _NUMTYPES.issuperset(map(type, x))
    if not ok:
        raise _Invalid("wrong type", f"expected numbers ({shape_desc})")
    try:
        return np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise _Invalid("wrong type", f"expected numbers ({shape_desc})") from exc


def _finite_ro(a: np.ndarray, lo: float | None, hi: float | None) -> np.ndarray:
    if a.size and not np.isfinite(a).all():
        raise _Invalid("not finite")
    if a.size and ((lo is not None and a.min() < lo) or (hi is not None and a.max() > hi)):
        raise _Invalid("out of range", f"values outside [{lo}, {hi}]")
    a.flags.writeable = False
    return a


def _encode_array(a: Any) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _load_vec(x: Any) -> np.ndarray:
    return _ro(np.array(x, dtype=np.float64))


def vec(n: int, lo: float | None = None, hi: float | None = None, desc: str = "") -> Spec:
    """A float vector of exactly ``n`` finite values -> read-only ndarray (n,)."""

    def decode(x: Any) -> np.ndarray:
        if not isinstance(x, (list, tuple)):
            raise _Invalid("wrong type", f"expected list ({n} numbers), got {type(x).__name__}")
        if len(x) != n:
            raise _Invalid("wrong shape", f"expected ({n},), got {len(x)} items")
        if not _NUMTYPES.issuperset(map(type, x)):
            raise _Invalid("wrong type", f"expected numbers ({n} numbers)")
        if not all(map(math.isfinite, x)):
            raise _Invalid("not finite")
        if (lo is not None and min(x) < lo) or (hi is not None and max(x) > hi):
            raise _Invalid("out of range", f"values outside [{lo}, {hi}]")
        return _load_vec(x)

    item = _number_schema("number", lo, hi)
    sch = {"type": "array", "items": item, "minItems": n, "maxItems": n}
    if desc:
        sch["description"] = desc
    return Spec(decode, _encode_array, sch, _wire_list(_wire_float(lo, hi), n, n), _load_vec, lazy=True, vec_len=n)


def mat(
    cols: int,
    max_rows: int = 100_000,
    lo: float | None = None,
    hi: float | None = None,
    desc: str = "",
    min_rows: int = 0,
) -> Spec:
    """A (k, cols) float matrix with min_rows <= k <= max_rows -> read-only ndarray."""

    def load(x: Any) -> np.ndarray:
        return _ro(np.array(x, dtype=np.float64) if len(x) else np.zeros((0, cols)))

    def decode(x: Any) -> np.ndarray:
        if not isinstance(x, (list, tuple)):
            raise _Invalid("wrong type", f"expected list of rows, got {type(x).__name__}")
        if len(x) > max_rows:
            raise _Invalid("too long", f"{len(x)} > {max_rows} rows")
        if len(x) < min_rows:
            raise _Invalid("wrong shape", f"{len(x)} < {min_rows} rows")
        if len(x) == 0:
            return load(x)
        for row in x:
            if not isinstance(row, (list, tuple)) or len(row) != cols:
                raise _Invalid("wrong shape", f"every row must have {cols} numbers")
        a = _float_array(x, f"rows of {cols} numbers")
        return _finite_ro(a, lo, hi)

    item = _number_schema("number", lo, hi)
    row = {"type": "array", "items": item, "minItems": cols, "maxItems": cols}
    sch = {"type": "array", "items": row, "maxItems": max_rows}
    if min_rows:
        sch["minItems"] = min_rows
    if desc:
        sch["description"] = desc
    wire = _wire_list(_wire_list(_wire_float(lo, hi), cols, cols), min_rows, max_rows)
    return Spec(decode, _encode_array, sch, wire, load, lazy=True)


def optional(spec: Spec, empty: Any) -> Spec:
    """``spec`` or nothing: the field may be absent or an empty list, both decoding to
    ``empty`` (read-only, e.g. ``np.zeros(0)``), and an empty value is not encoded at
    all, so records without it stay as small as, and identical to, those of before it
    existed. Anything else must satisfy ``spec`` (a list field: vec or mat)."""
    empty = _ro(np.array(empty))
    inner, inner_load = spec.decode, spec.load or (lambda x: x)

    def decode(x: Any) -> Any:
        if isinstance(x, (list, tuple)) and len(x) == 0:
            return empty
        return inner(x)

    def load(x: Any) -> Any:
        return empty if len(x) == 0 else inner_load(x)

    # msgspec has no "n items or none": the wire type drops the minimum and wire_ok keeps it
    items, meta = get_args(spec.wire)
    min_len = meta.min_length or 0

    def wire_ok(x: Any) -> bool:
        return len(x) == 0 or len(x) >= min_len

    sch = {"anyOf": [{"type": "array", "items": {"type": "number"}, "maxItems": 0}, spec.schema]}
    if "description" in spec.schema:
        sch["description"] = spec.schema["description"] + " (optional: absent or [] = none)"
    wire = _annotated(items, msgspec.Meta(max_length=meta.max_length))
    return replace(spec, decode=decode, schema=sch, wire=wire, load=load, wire_ok=wire_ok, optional=True, vec_len=0)


def ivec(max_len: int = 100_000, lo: int | None = None, hi: int | None = None, desc: str = "") -> Spec:
    """A variable-length integer vector -> read-only int64 ndarray."""
    lo64 = _I64[0] if lo is None else max(lo, _I64[0])
    hi64 = _I64[1] if hi is None else min(hi, _I64[1])

    def load(x: Any) -> np.ndarray:
        return _ro(np.array(x, dtype=np.int64) if len(x) else np.zeros(0, dtype=np.int64))

    def decode(x: Any) -> np.ndarray:
        if not isinstance(x, (list, tuple)):
            raise _Invalid("wrong type", f"expected list of integers, got {type(x).__name__}")
        if len(x) > max_len:
            raise _Invalid("too long", f"{len(x)} > {max_len}")
        for v in x:
            if isinstance(v, bool) or not isinstance(v, int):
                raise _Invalid("wrong type", "expected integers")
        if x and (min(x) < lo64 or max(x) > hi64):  # before int64 conversion, which would overflow
            raise _Invalid("out of range", f"values outside [{lo}, {hi}]")
        return load(x)

    item = _number_schema("integer", lo, hi)
    sch = {"type": "array", "items": item, "maxItems": max_len}
    if desc:
        sch["description"] = desc
    wire = _wire_list(_wire_int(lo64, hi64), 0, max_len)
    return Spec(decode, lambda a: [int(v) for v in np.asarray(a).ravel()], sch, wire, load, lazy=True)


def raw(max_len: int = 16 * 1024 * 1024, desc: str = "") -> Spec:
    """Raw bytes (images). In JSON (export) they are base64 strings."""

    def decode(x: Any) -> bytes:
        if not isinstance(x, (bytes, bytearray)):
            raise _Invalid("wrong type", f"expected bytes, got {type(x).__name__}")
        if len(x) > max_len:
            raise _Invalid("too long", f"{len(x)} > {max_len} bytes")
        return bytes(x)

    sch = {"type": "string", "contentEncoding": "base64"}
    if desc:
        sch["description"] = desc
    return Spec(decode, bytes, sch, Annotated[bytes, msgspec.Meta(max_length=max_len)])


def record(cls: type) -> Spec:
    """A nested record dataclass (itself declared with specs and compiled)."""

    def decode(x: Any) -> Any:
        return decode_record(cls, x)

    return Spec(decode, encode_record, json_schema(cls), _plan(cls).wire, _plan(cls).build)


def records(cls: type, max_len: int = 256) -> Spec:
    """A list of nested records -> tuple."""

    def decode(x: Any) -> tuple:
        if not isinstance(x, (list, tuple)):
            raise _Invalid("wrong type", f"expected list, got {type(x).__name__}")
        if len(x) > max_len:
            raise _Invalid("too long", f"{len(x)} > {max_len}")
        out = []
        for i, item in enumerate(x):
            try:
                out.append(decode_record(cls, item))
            except _Invalid as exc:
                raise _Invalid(exc.reason, exc.detail, f"{i}" + (f".{exc.sub}" if exc.sub else "")) from None
        return tuple(out)

    sch = {"type": "array", "items": json_schema(cls), "maxItems": max_len}
    wire = _wire_list(_plan(cls).wire, 0, max_len)
    return Spec(decode, lambda rs: [encode_record(r) for r in rs], sch, wire, _tuple_of(_plan(cls).build))


def keyed(cls: type, keys: tuple[str, ...]) -> Spec:
    """A map from a fixed set of keys (all optional) to records -> dict."""

    def decode(x: Any) -> dict:
        if not isinstance(x, dict):
            raise _Invalid("wrong type", f"expected map, got {type(x).__name__}")
        out = {}
        for k, item in x.items():
            if k not in keys:
                raise _Invalid("unknown key", f"{k!r} not one of {', '.join(keys)}")
            try:
                out[k] = decode_record(cls, item)
            except _Invalid as exc:
                raise _Invalid(exc.reason, exc.detail, f"{k}" + (f".{exc.sub}" if exc.sub else "")) from None
        return out

    sch = {"type": "object", "properties": {k: json_schema(cls) for k in keys}, "additionalProperties": False}
    wire: Any = dict.__class_getitem__((_literal(keys), _plan(cls).wire))  # dict[Literal[keys], Wire]
    return Spec(
        decode,
        lambda d: {k: encode_record(r) for k, r in d.items()},
        sch,
        wire,
        _map_of(_plan(cls).build),
    )


def _tuple_of(build_one: Callable[[Any], Any]) -> Callable[[list], tuple]:
    return lambda ws: tuple(map(build_one, ws))


def _map_of(build_one: Callable[[Any], Any]) -> Callable[[dict], dict]:
    return lambda ws: {k: build_one(w) for k, w in ws.items()}


def spec_of(f) -> Spec:
    return f.metadata["spec"]


# --- compiled records --------------------------------------------------------------
#: A record's cross-field check: ``check(r) -> (field, reason, detail) | None``. ``r`` is
#: either the decoded record or its wire struct (arrays still lists, absent optional
#: fields empty), so a check may use only what both have: attributes and ``len``.
Check = Callable[[Any], "tuple[str, str, str] | None"]


class _Lazy:
    """A field read on first access: the decoded record keeps its wire list under
    ``_raw_<name>`` and this builds (and caches) the read-only ndarray. A non-data
    descriptor, so a record built by its constructor (value in the instance dict) never
    reaches it."""

    __slots__ = ("name", "raw", "load")

    def __init__(self, name: str, load: Callable[[Any], Any]) -> None:
        self.name, self.raw, self.load = name, _raw(name), load

    def __get__(self, obj: Any, cls: type | None = None) -> Any:
        if obj is None:
            return self
        d = obj.__dict__
        return d.setdefault(self.name, self.load(d[self.raw]))


class _LazyVectors:
    """The fixed-length float vectors of a record, built together on the first read of
    any of them: one ndarray over all their values and a read-only view per field (a
    slave/state has ten; one at a time costs four times as much)."""

    __slots__ = ("raws", "total", "views")

    def __init__(self, members: list[tuple[str, int]]) -> None:
        self.raws = tuple(_raw(n) for n, _ in members)
        self.total = sum(k for _, k in members)
        ends = list(itertools.accumulate(k for _, k in members))
        self.views = tuple((n, e - k, e) for (n, k), e in zip(members, ends))

    def load(self, d: dict) -> None:
        flat = np.fromiter(itertools.chain.from_iterable([d[r] for r in self.raws]), np.float64, self.total)
        flat.setflags(write=False)  # and so every view of it
        for name, start, end in self.views:
            d.setdefault(name, flat[start:end])


class _LazyVector:
    __slots__ = ("name", "group")

    def __init__(self, name: str, group: _LazyVectors) -> None:
        self.name, self.group = name, group

    def __get__(self, obj: Any, cls: type | None = None) -> Any:
        if obj is None:
            return self
        d = obj.__dict__
        self.group.load(d)
        return d[self.name]


@dataclass(frozen=True)
class Plan:
    specs: tuple[tuple[str, Spec], ...]
    wire: type  # msgspec.Struct: the fields, in order, with their wire types
    decode: Callable[[Any], Any]  # msgpack bytes -> ``wire`` (msgspec, in C)
    build: Callable[[Any], Any]  # ``wire`` -> the record, or _Refused
    checks: tuple[Check, ...]
    check: Callable[[Any], Any]  # raises _Refused where ``build`` would, without building (if it can)
    encoders: tuple[tuple[str, Callable[[Any], Any], bool], ...]


def _raw(name: str) -> str:
    return "_raw_" + name


def compile_record(cls: type[T]) -> type[T]:
    """Build ``cls``'s fast decoder (a msgspec Struct of its wire types) and install its
    lazy fields; ``cls`` is a dataclass whose fields carry specs. Returns ``cls``."""
    specs = tuple((f.name, spec_of(f)) for f in fields(cast(Any, cls)) if "spec" in f.metadata)
    # a lazy field's wire attribute is the instance-dict key its list is kept under, so
    # msgspec's asdict() is the instance dict as it is; a property keeps its own name
    # readable on the wire struct for the cross-field checks
    struct_fields: list = []
    namespace: dict = {}
    for n, sp in specs:
        attr = _raw(n) if sp.lazy else n
        if sp.optional:
            struct_fields.append((attr, sp.wire, msgspec.field(default=(), name=n)))
        else:
            struct_fields.append((attr, sp.wire, msgspec.field(name=n)))
        if sp.lazy:
            namespace[n] = property(operator.attrgetter(attr))
            if not sp.vec_len:
                setattr(cls, n, _Lazy(n, sp.load))  # type: ignore[arg-type]
    vectors = [(n, sp.vec_len) for n, sp in specs if sp.vec_len]
    if vectors:
        group = _LazyVectors(vectors)
        for n, _ in vectors:
            setattr(cls, n, _LazyVector(n, group))
    wire = msgspec.defstruct(
        f"{cls.__name__}Wire", struct_fields, kw_only=True, forbid_unknown_fields=True, gc=False, namespace=namespace
    )
    checks = tuple(cls.__dict__.get("CHECKS", ()))
    cls._plan = Plan(  # type: ignore[attr-defined]
        specs=specs,
        wire=wire,
        decode=msgspec.msgpack.Decoder(wire).decode,
        build=(build := _builder(cls, specs, checks)),
        checks=checks,
        check=_checker(specs, checks, build),
        encoders=tuple((n, sp.encode, sp.optional) for n, sp in specs),
    )
    return cls


def _builder(cls: type, specs: tuple[tuple[str, Spec], ...], checks: tuple[Check, ...]) -> Callable[[Any], Any]:
    """``build(w)``: the record ``cls`` from its decoded wire struct ``w``, or _Refused for
    what the wire types cannot check (the reference checks then say what is wrong)."""
    new, set_dict, asdict = object.__new__, object.__setattr__, msgspec.structs.asdict
    eager = tuple((n, sp.load) for n, sp in specs if sp.load is not None and not sp.lazy)
    wire_ok = tuple(
        (operator.attrgetter(_raw(n) if sp.lazy else n), sp.wire_ok) for n, sp in specs if sp.wire_ok is not None
    )

    if not (eager or wire_ok or checks):

        def build(w: Any) -> Any:
            obj: Any = new(cls)
            set_dict(obj, "__dict__", asdict(w))  # frozen: no __setattr__; the constructor does the same
            return obj

        return build

    def build_checked(w: Any) -> Any:
        for get, ok in wire_ok:
            if not ok(get(w)):
                raise _Refused
        for check in checks:
            if check(w) is not None:
                raise _Refused
        d = asdict(w)
        for name, load in eager:
            d[name] = load(d[name])
        obj: Any = new(cls)
        set_dict(obj, "__dict__", d)
        return obj

    return build_checked


def _checker(specs: tuple[tuple[str, Spec], ...], checks: tuple[Check, ...], build: Callable) -> Callable[[Any], Any]:
    """``check(w)``: raises _Refused where ``build(w)`` would. Without nested records (whose
    own checks run as they are built) it skips the build: a third of a decode's cost."""
    if any(sp.load is not None and not sp.lazy for _, sp in specs):
        return build
    wire_ok = tuple(
        (operator.attrgetter(_raw(n) if sp.lazy else n), sp.wire_ok) for n, sp in specs if sp.wire_ok is not None
    )

    def check(w: Any) -> None:
        for get, ok in wire_ok:
            if not ok(get(w)):
                raise _Refused
        for c in checks:
            if c(w) is not None:
                raise _Refused

    return check


def _plan(cls: type) -> Plan:
    plan = cls.__dict__.get("_plan")
    if plan is None:
        raise TypeError(f"{cls.__name__} is not compiled (schema.compile_record)")
    return plan


def build(cls: type, w: Any) -> Any:
    """The record ``cls`` from its decoded wire struct (see :func:`_builder`)."""
    return cls.__dict__["_plan"].build(w)


def copy_with(obj: T, **changes: Any) -> T:
    """``obj`` with some fields replaced, without re-running the constructor (lazy fields
    stay lazy): ``dataclasses.replace`` without its cost, for stamping."""
    d = dict(obj.__dict__)
    d.update(changes)
    new = object.__new__(type(obj))
    object.__setattr__(new, "__dict__", d)
    return new


def decode_record(cls: type, x: Any) -> Any:
    """Reference decoding: validate a plain dict against ``cls``'s specs and build the
    dataclass, or raise _Invalid naming the field and the reason."""
    if not isinstance(x, dict):
        raise _Invalid("wrong type", f"expected map, got {type(x).__name__}")
    plan = _plan(cls)
    names = {n for n, _ in plan.specs}
    for k in x:
        if k not in names:
            raise _Invalid("unknown field", f"{k!r}", sub=str(k))
    kw = {}
    for name, sp in plan.specs:
        if name not in x:
            if sp.optional:
                continue  # the dataclass default
            raise _Invalid("missing field", sub=name)
        try:
            kw[name] = sp.decode(x[name])
        except _Invalid as exc:
            raise _Invalid(exc.reason, exc.detail, name + (f".{exc.sub}" if exc.sub else "")) from None
    obj = cls(**kw)
    for check in plan.checks:  # cross-field consistency
        bad = check(obj)
        if bad is not None:
            raise _Invalid(bad[1], bad[2], bad[0])
    return obj


def encode_record(obj: Any) -> dict:
    out = {}
    for name, enc, optional_ in _plan(type(obj)).encoders:
        v = getattr(obj, name)
        if optional_ and len(v) == 0:
            continue  # absent: the same record as before the field existed
        out[name] = enc(v)
    return out


def json_schema(cls: type) -> dict:
    specs = _plan(cls).specs
    sch: dict = {
        "type": "object",
        "properties": {name: sp.schema for name, sp in specs},
        "required": [name for name, sp in specs if not sp.optional],
        "additionalProperties": False,
    }
    if cls.__doc__:
        sch["description"] = cls.__doc__.strip().splitlines()[0]
    return sch


def to_json_value(obj: Any) -> Any:
    """A record as JSON-ready plain values (bytes as base64), for export."""

    def conv(v: Any) -> Any:
        if isinstance(v, (bytes, bytearray)):
            return base64.b64encode(v).decode("ascii")
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, list):
            return [conv(x) for x in v]
        return v

    return conv(encode_record(obj))


def wrap_invalid(type_name: str, exc: _Invalid) -> MessageError:
    return MessageError(type_name, exc.sub, exc.reason, exc.detail)
