"""A real perception process over real Zenoh on loopback, flooded on world/state by a
second session (issue 17.5): it keeps publishing perception/collision during the flood,
is back at >= 25 Hz once it ends, and counts what it dropped.

This test stands in for the slave: it publishes the true world/state (the demo's ball
next to the arm) at 60 Hz from one session, while a second session puts >= 1000 msg/s
for 10 s of absurd world/states (a 100 m box around everything, 63 obstacles near and
far, sub-millimetre bodies; and zero sizes and zero quaternions, which the wire refuses),
2 MB payloads and garbage. The
flood spoofs the world publisher's ``src`` (not authenticated without --secure) and both
stamp ``seq`` from one clock (microseconds), so whatever order and publisher rules the
bus keeps, the absurd worlds reach the node: this test is about what a frame costs
(which publisher the bus listens to is the bus's own test, issue 17.1).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest

from common.messages import Obstacle, WorldState
from common.netconfig import NetConfig
from common.robot_model import LEFT_NATURAL_POSTURE, NATURAL_POSTURE
from common.waiting import free_port, stop_process, wait_until
from common.zenoh_bus import open_bus

PY = sys.executable
FLOOD_S = 10.0  # [s]
FLOOD_HZ = 1000.0  # [msg/s]
WORLD_HZ = 60.0  # [Hz] the slave's world/state rate
AFTER_S = 6.0  # [s] measured after the flood ends (the first 0.5 s left out: the backlog drains)
MIN_HZ = 25.0  # [Hz] issue 17: perception keeps >= 25 Hz after the flood


def _ob(shape, size, pos, quat=(1.0, 0.0, 0.0, 0.0), name="o") -> Obstacle:
    return Obstacle(
        name=name, shape=shape, size=np.asarray(size, float), pos=np.asarray(pos, float), quat=np.asarray(quat, float)
    )


def _absurd(rng, k: int) -> dict:
    c = k % 6
    if c == 0:
        obs = [_ob("box", (100, 100, 100), (0, 0, 0))]
    elif c == 1:
        obs = [
            _ob(str(rng.choice(["box", "sphere", "capsule"])), rng.uniform(0.01, 0.5, 3), p, rng.uniform(-1, 1, 4))
            for p in rng.uniform([-0.5, -1.5, -1.0], [2.0, 1.0, 1.5], (63, 3))
        ]
    elif c == 2:  # huge boxes anywhere, and small ones 50-500 m away (beyond the Kinect's range)
        far = rng.uniform(50, 500, (31, 3)) * rng.choice([-1.0, 1.0], (31, 3))
        obs = [_ob("box", rng.uniform(1, 100, 3), rng.uniform(-500, 500, 3)) for _ in range(32)]
        obs += [_ob("box", (0.1, 0.1, 0.1), p) for p in far]
    elif c == 3:
        obs = [_ob("sphere", (5e-4, 0.0, 0.0), (0.8, -0.5, 0.3)), _ob("box", (0.1, 0.1, 2e-4), (0.9, -0.4, 0.3))]
    elif c == 4:
        obs = [_ob("sphere", (0.0, 0.0, 0.0), (0.8, -0.5, 0.3))]  # refused on the wire: "degenerate"
    else:
        obs = [_ob("box", (0.1, 0.1, 0.1), (0.9, -0.4, 0.3), (0.0, 0.0, 0.0, 0.0))]
    return WorldState(q_right=NATURAL_POSTURE, q_left=LEFT_NATURAL_POSTURE, obstacles=tuple(obs)).to_dict()


class Stamper:
    """Encodes messages with seq = a shared microsecond clock and this publisher's src,
    the base fields first (as the bus's encoder writes them), the body packed once."""

    def __init__(self, src: int) -> None:
        self.src = src

    @staticmethod
    def body(d: dict) -> tuple[int, bytes]:
        """(pairs, bytes) of ``d`` without its base fields, to stamp again and again."""
        rest = {k: v for k, v in d.items() if k not in ("v", "seq", "stamp_ns", "src")}
        return len(rest), b"".join(msgpack.packb(k) + msgpack.packb(v, use_bin_type=True) for k, v in rest.items())

    def __call__(self, body: tuple[int, bytes]) -> bytes:
        n, packed = body
        now = time.time_ns()
        head = msgpack.packb({"v": 1, "seq": now // 1000, "stamp_ns": now, "src": self.src})
        pairs = n + 4  # the map header of head, rewritten for all the pairs
        return (bytes([0x80 | pairs]) if pairs < 16 else b"\xde" + pairs.to_bytes(2, "big")) + head[1:] + packed


def _net(port: int) -> NetConfig:
    return NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",))


@pytest.mark.slow
def test_perception_keeps_publishing_through_a_world_state_flood(tmp_path):
    port = free_port()
    log_path = tmp_path / "perception.log"
    metrics_path = tmp_path / "perception.json"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [PY, "-m", "telerobot", "perception", "--scenario", "demo", "--listen", f"tcp/127.0.0.1:{port}",
             "--metrics", str(metrics_path)],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    bus = open_bus(_net(port))
    flood_bus = None
    stop = threading.Event()
    rx: list[int] = []
    bus.tap(lambda _t, _d, ns: rx.append(ns), "perception/collision")
    ball = _ob("sphere", (0.05, 0.0, 0.0), (0.64, -0.54, 0.45), name="ball")
    world = WorldState(q_right=NATURAL_POSTURE, q_left=LEFT_NATURAL_POSTURE, obstacles=(ball,)).to_dict()
    world_body = Stamper.body(world)

    src = int(np.random.default_rng().integers(1, 2**52))  # the world publisher's id, spoofed by the flood

    def publish_world() -> None:  # the slave's world/state
        stamp, k, t0 = Stamper(src), 0, time.monotonic()
        while not stop.is_set():
            bus.send_raw("world/state", stamp(world_body))
            k += 1
            stop.wait(max(0.0, t0 + k / WORLD_HZ - time.monotonic()))

    worlds = threading.Thread(target=publish_world, daemon=True)
    try:
        worlds.start()
        wait_until(lambda: len(rx) > 60, 120, "perception/collision from the perception process", [proc])
        t_flood0 = time.time_ns()
        flood_bus = open_bus(_net(port))  # the second session
        stamp, rng = Stamper(src), np.random.default_rng(0)
        absurd = [Stamper.body(_absurd(rng, k)) for k in range(50)]
        big = Stamper.body({"blob": b"x" * 2_000_000})  # 2 MB, an unknown field
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < FLOOD_S:
            if n % 50 == 49:
                flood_bus.send_raw("world/state", stamp(big))
            elif n % 50 == 48:
                flood_bus.send_raw("world/state", b"\xc1garbage")
            else:
                flood_bus.send_raw("world/state", stamp(absurd[n % len(absurd)]))
            n += 1
            time.sleep(max(0.0, t0 + n / FLOOD_HZ - time.monotonic()))
        t_flood1 = time.time_ns()
        flood_rate = n / FLOOD_S
        flood_bus.close()
        flood_bus = None
        wait_until(lambda: time.time_ns() > t_flood1 + AFTER_S * 1e9, AFTER_S + 5, "the measuring window", [proc])
        assert proc.poll() is None, "perception died"
    finally:
        stop.set()
        worlds.join(timeout=5)
        rc = stop_process(proc, log_path=log_path)
        if flood_bus is not None:
            flood_bus.close()
        bus.close()
    out = log_path.read_text(errors="replace")
    r = np.array(rx)

    def rate(a: float, b: float) -> float:
        return float(((r >= a) & (r < b)).sum() / ((b - a) / 1e9))

    before = rate(t_flood0 - 2e9, t_flood0)
    during = rate(t_flood0, t_flood1)
    after = rate(t_flood1 + 0.5e9, t_flood1 + AFTER_S * 1e9)
    gaps = np.diff(r[(r >= t_flood0) & (r < t_flood1 + AFTER_S * 1e9)]) / 1e6
    m = json.loads(metrics_path.read_text())
    nm = m["node_metrics"]
    summary = (
        f"flood {flood_rate:.0f} msg/s for {FLOOD_S:g} s; perception/collision {before:.1f} Hz before, "
        f"{during:.1f} during, {after:.1f} after; longest gap {gaps.max():.0f} ms; "
        f"dropped obstacles {nm['perception_obstacles_rejected']}; bus rejections {m.get('rejected')}; "
        f"perception ticks {m['ticks']}, overruns {m['overruns']}"
    )
    print(summary)
    assert rc == 0 and "Traceback" not in out, out[-3000:]
    assert flood_rate >= 0.95 * FLOOD_HZ, summary
    # >= 25 Hz; on a host too loaded to give 25 Hz even before the flood (a shared CI
    # machine), back to 90 % of what it gave then
    assert after >= min(MIN_HZ, 0.9 * before), summary
    assert gaps.max() < 1000.0, summary  # never silent for a second, flood or not
    dropped = set(nm["perception_obstacles_rejected"])
    assert {"too large", "out of view", "degenerate size"} <= dropped, summary
    # the garbage and the blobs, and the bodies no geometry has, counted by the bus
    assert m.get("rejected", {}).get("degenerate", 0) > 0 and sum(m["rejected"].values()) > 0, summary
