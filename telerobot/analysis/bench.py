"""`telerobot bench` workloads: medians of the hot paths, measured in one run.

The machine is shared and noisy, so each figure is a median over many repetitions and
the comparisons that matter are ratios inside one run (``nn_tick_us`` against
``memory_floor_us``). Each workload is a function returning a dict of figures.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import statistics
import time
from collections.abc import Callable

import numpy as np

log = logging.getLogger(__name__)


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall time of each of ``repeats`` calls [s]."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _median_us(fn: Callable[[], object], repeats: int, warmup: int = 50) -> float:
    for _ in range(warmup):
        fn()
    return statistics.median(_times(fn, repeats)) * 1e6


def bench_networks(repeats: int = 300) -> dict:
    from slave.rbfnn import bench

    return bench(repeats=repeats)


def bench_mcap() -> dict:
    """The mcap library's writer alone on the recorder's messages (next to
    ``record_msgs_per_s``: the recorder's own cost is their ratio, >= 0.4 the target), and
    the recorder's own writer on the same messages (``recording_write_msgs_per_s``:
    common/mcap_writer.py, the same bytes)."""
    from common.recorder import bench_mcap_write, bench_recording_write

    return {
        "mcap_write_msgs_per_s": bench_mcap_write()["msgs_per_s"],
        "recording_write_msgs_per_s": bench_recording_write()["msgs_per_s"],
    }


def bench_receive(seconds: float = 3.0, flood_hz: float = 2000.0, rounds: int = 2) -> dict:
    """What a flood on a subscribed topic costs a 1 kHz loop: Zenoh callbacks that push each
    payload (the receive path before ring channels) against a ring drained at the tick.

    One process ticks at 1 kHz: ``take()`` of master/command, then a fixed piece of numpy
    work; a flood process sends ``flood_hz`` msg/s (garbage and absurd-but-valid) to it.
    Figures per path: the tick's own time (take + work) p50/p99 and how late ticks start
    (p99) [µs], against the same loop without the flood, in alternating rounds."""
    import subprocess
    import sys

    from common.netconfig import NetConfig
    from common.waiting import free_port
    from common.zenoh_bus import ZenohBus

    x = np.random.default_rng(0).standard_normal(8000)

    def work() -> None:
        np.sin(x).sum()  # ~0.1 ms single-threaded: stands in for a control tick's numerics

    def loop(sub, n: int) -> tuple[list[float], list[float]]:
        steps, late = [], []
        t0, k = time.perf_counter(), 0
        for _ in range(n):
            due = t0 + k * 1e-3
            while (now := time.perf_counter()) < due:
                time.sleep(max(0.0, due - now - 5e-5))
            late.append((now - due) * 1e6)
            sub.take()
            work()
            end = time.perf_counter()
            steps.append((end - now) * 1e6)
            k += 1
            if end - (t0 + k * 1e-3) > 0.01:  # a long stall (the machine): start again, as the host does
                t0, k = end, 0
        return steps, late

    out: dict = {}
    acc: dict[str, list[tuple[list[float], list[float]]]] = {}
    n = int(seconds * 1000)
    for _ in range(rounds):
        for path in ("callback", "ring"):
            ep = f"tcp/127.0.0.1:{free_port()}"
            robot = f"rx{path}"
            with ZenohBus.open(
                NetConfig(mode="peer", robot=robot, listen=(ep,), connect=()), channels=path == "ring"
            ) as bus:
                sub = bus.subscribe("master/command")
                acc.setdefault(f"{path}_quiet", []).append(loop(sub, n // 3))
                flood = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "telerobot.analysis.flood",
                        ep,
                        "--robot",
                        robot,
                        "--topics",
                        "master/command",
                        "--rate",
                        str(flood_hz),
                        "--duration",
                        str(seconds + 5),
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                try:
                    deadline = time.monotonic() + 30
                    while sub.received < 200 and time.monotonic() < deadline:  # the flood has arrived
                        sub.take()
                        time.sleep(0.01)
                    acc.setdefault(path, []).append(loop(sub, n))
                    out[f"receive_{path}_payloads"] = out.get(f"receive_{path}_payloads", 0) + sub.received
                finally:
                    flood.kill()
                    flood.wait()
    for key, runs in acc.items():
        steps = [x for s, _ in runs for x in s]
        late = [x for _, lt in runs for x in lt]
        out[f"receive_{key}_step_p50_us"] = float(np.percentile(steps, 50))
        out[f"receive_{key}_step_p99_us"] = float(np.percentile(steps, 99))
        out[f"receive_{key}_late_p99_us"] = float(np.percentile(late, 99))
    out["receive_flood_msgs_per_s"] = flood_hz
    return out


def _slave_ticker(node, feedback: bool = False, encode: bool = False) -> Callable[[], None]:
    """One slave tick as the bench drives it: a 5 cm sway of the target with the
    ellipse's period, a fresh master/command every 10th tick (the master publishes at
    100 Hz, the slave ticks at 1 kHz). ``feedback``: the node's own perception/collision
    (``perception.source = "truth"``, 30 Hz) comes back to it as its input, as in the
    in-process runtime, so the kinematic level sees the obstacles. ``encode``: every
    message the tick publishes is stamped and encoded, as its host does."""
    from common.bus import Subscription
    from common.messages import MasterCommand
    from common.node import Inbox

    sub = Subscription("master/command", mode="latest")
    subs = {"master/command": sub}
    if feedback:
        subs["perception/collision"] = Subscription("perception/collision", mode="latest")
    inbox = Inbox(subs)
    x0 = node.controller.x_e.copy()
    w = 2 * np.pi / 2.5  # [rad/s]
    state = {"k": 0}

    def tick() -> None:
        k = state["k"] = state["k"] + 1
        if k % 10 == 1:  # the master's side: only on the ticks that get a command
            t = k * 1e-3
            x = x0 + np.array([0.0, 0.05 * np.sin(w * t), 0.0])
            v = np.array([0.0, 0.05 * w * np.cos(w * t), 0.0])
            sub.push(MasterCommand(x_d=x, xdot_d=v).stamped(k, k * 1_000_000).to_bytes(), k * 1_000_000)
        inbox.refresh()
        out = node.step(k * 1_000_000, inbox)
        for topic, msg in out:
            fed_back = feedback and topic == "perception/collision"
            if encode or fed_back:
                data = msg.stamped(k, k * 1_000_000).to_bytes()
                if fed_back:
                    subs[topic].push(data, k * 1_000_000)

    return tick


def bench_slave_tick(repeats: int = 2000, demo_from_s: float = 7.0) -> dict:
    """One whole slave tick (kinematic level, dynamic level with full-size networks, one
    MuJoCo step, the messages it builds; ``_slave_ticker``). ``slave_tick_us`` without an
    obstacle, ``slave_tick_obstacle_us`` with experiment C's ball (the true distance every
    tick). ``slave_tick_demo_us``: the README demo's scenario from ``demo_from_s`` on
    (its ball in the arm's way), its collision points fed back at 30 Hz and every
    published message encoded: the tick the demo's deadlines see, less Zenoh's put (the
    demo's own step_p50_us, 433 µs on a quiet host, has the bus too)."""
    from common import scenario
    from slave.node import SlaveNode

    def ticker(name: str, overrides: list[str], **how: bool) -> Callable[[], None]:
        return _slave_ticker(SlaveNode.from_scenario(scenario.load(name, overrides)), **how)

    idle = ticker("idle", ["controller.mode=full", "perception.source=none", "sim.payload_kg=1.3"])
    ball = ticker("collision_avoidance", ["perception.source=truth"])
    demo = ticker("demo", ["perception.source=truth"], feedback=True, encode=True)
    return {
        "slave_tick_us": _median_us(idle, repeats, warmup=200),
        "slave_tick_obstacle_us": _median_us(ball, repeats // 2, warmup=200),
        "slave_tick_demo_us": _median_us(demo, repeats // 2, warmup=int(demo_from_s * 1000)),
    }


SLAVE_SCALING_OBSTACLES = (1, 4, 16)


def slave_scaling(ticks: int = 1500, warmup: int = 200, seed: int = 0) -> list[dict]:
    """Rows of the scaling table: the slave tick against 1, 4 and 16 obstacles (the
    perception rows' scattered set, perception.bench.scattered_obstacles), the
    collision_avoidance scenario with perception.source = "truth": the true distance
    every tick, the true per-link collision points at 30 Hz fed back to the kinematic
    level. Median, p99 and mean [µs]: the 30 Hz per-link pass is in the tail and the
    mean, not the median."""
    from common import scenario
    from common.config import from_dict
    from common.messages import Obstacle
    from perception.bench import scattered_obstacles
    from slave.config import ControllerConfig, SimSection, SlaveConfig, obstacles_from_list
    from slave.node import SlaveNode

    sc = scenario.load("collision_avoidance", ["perception.source=truth"])
    rows = []
    for n in SLAVE_SCALING_OBSTACLES:
        tables = [  # perception's obstacles as [[obstacles]] tables (sizes: as many as the shape has)
            {
                "name": o["name"],
                "shape": o["shape"],
                "size": [float(v) for v in o["size"][: Obstacle.SIZES_USED[o["shape"]]]],
                "pos": [float(v) for v in o["pos"]],
                "quat": [float(v) for v in o["quat"]],
            }
            for o in scattered_obstacles(n, seed)
        ]
        node = SlaveNode(
            from_dict(SlaveConfig, sc.section("slave"), "slave"),
            from_dict(ControllerConfig, sc.section("controller"), "controller"),
            from_dict(SimSection, sc.section("sim"), "sim"),
            obstacles_from_list(tables),
            collision_source="truth",
        )
        tick = _slave_ticker(node, feedback=True)
        for _ in range(warmup):
            tick()
        us = np.array(_times(tick, ticks)) * 1e6
        rows.append(
            {
                "component": "slave",
                "obstacles": n,
                "slave_tick_us": float(np.median(us)),
                "slave_tick_p99_us": float(np.percentile(us, 99)),
                "slave_tick_mean_us": float(us.mean()),
                "holds": node.holds,  # 0: the feedback kept perception fresh (no watchdog hold)
            }
        )
    return rows


def bench_kinematic() -> dict:
    from slave.kinematic import bench_kinematic_tick_us

    return {"kinematic_tick_us": bench_kinematic_tick_us()}


def bench_perception() -> dict:
    from perception.bench import bench

    return bench()


def perception_scaling() -> list[dict]:
    from perception.bench import scaling

    return scaling()


def bench_record() -> dict:
    """Sustained messages/s from Zenoh into MCAP (common.recorder.bench_record), the bench
    publisher's own rate (a recorder that keeps up is limited by it) and the writer
    thread's CPU time per message [µs]."""
    from common.recorder import bench_record as run_record

    r = run_record()
    return {
        "record_msgs_per_s": r["msgs_per_s"],
        "record_publish_msgs_per_s": r["publish_msgs_per_s"],
        "record_cpu_us_per_msg": r["cpu_us_per_msg"],
    }


def recorder_scaling() -> list[dict]:
    from telerobot.analysis.record_scaling import scaling

    return scaling()


def bench_codec(repeats: int = 20_000) -> dict:
    """Decoding + validating slave/state and master/command (``from_bytes``) against
    ``msgpack.unpackb`` of the same bytes, and encoding (``to_bytes``): medians of single
    calls taken in turn, so all see the same machine, less the cost of timing an empty
    call. The messages are as full as the nodes send them. Decoded arrays are built when
    first read: ``decode_read_us`` is a decode followed by reading every field once."""
    import msgpack

    from common.messages import MasterCommand, SlaveState

    rng = np.random.default_rng(1)
    v7 = lambda s=1.0: rng.uniform(-s, s, 7)  # noqa: E731
    msgs = {
        "slave_state": SlaveState(
            seq=123_456,
            stamp_ns=1_700_000_000_123_456_789,
            src=2**52 + 17,
            t=123.456,
            q=v7(),
            dq=v7(),
            tau=v7(50),
            q_d=v7(),
            dq_d=v7(),
            e_theta=v7(0.01),
            rho=np.abs(v7()),
            q_p=v7(),
            x_e=v7()[:3],
            x_d=v7()[:3],
            alpha=0.3,
            d=0.25,
            cmd_seq=12_345,
            collision_seq=4_567,
            rho_paper=np.abs(v7()),
        ),
        "master_command": MasterCommand(
            seq=12_345, stamp_ns=1_700_000_000_123_456_789, src=2**52 + 3, x_m=v7(100)[:3], x_d=v7()[:3]
        ),
    }
    clock = time.perf_counter
    out: dict = {}

    def read_all(cls: type, names: list[str], data: bytes) -> None:
        msg = cls.from_bytes(data)
        for name in names:
            getattr(msg, name)

    for name, msg in msgs.items():
        data = msg.to_bytes()
        fns = {
            "decode_us": functools.partial(type(msg).from_bytes, data),
            "msgpack_unpack_us": functools.partial(msgpack.unpackb, data, raw=False),
            "decode_read_us": functools.partial(read_all, type(msg), [f.name for f in dataclasses.fields(msg)], data),
            "encode_us": msg.to_bytes,
            "empty": functools.partial(int, 0),
        }
        times: dict[str, list[float]] = {k: [] for k in fns}
        for r in range(repeats + 500):  # the first 500 warm up
            for key, fn in fns.items():
                t0 = clock()
                fn()
                t = clock() - t0
                if r >= 500:
                    times[key].append(t)
        empty = statistics.median(times.pop("empty"))
        med = {k: (statistics.median(v) - empty) * 1e6 for k, v in times.items()}
        out.update({f"{name}_{k}": v for k, v in med.items()})
        out[f"{name}_decode_ratio"] = med["decode_us"] / med["msgpack_unpack_us"]
    return out


def bench_sim() -> dict:
    from slave.sim import bench_step_us

    return {"sim_step_us": bench_step_us()}


# How cost grows with the work (issue 18): each entry returns rows of one table, a row a
# dict {"component": <process part>, <the work's parameters>..., <figures>...}; the
# "scaling" workload concatenates them under "scaling". To add a part, append a function
# returning its rows (e.g. "slave": the tick against 1, 4 and 16 obstacles; "recorder":
# msgs/s against 1 and 4 robots on one router), using the parameter names already here
# where they mean the same (obstacles, depth, robots).
SCALING: dict[str, Callable[[], list[dict]]] = {
    "perception": perception_scaling,  # the frame against 1, 4, 16 obstacles x QVGA, VGA depth
    "recorder": recorder_scaling,  # 1 and 4 robots' sessions through one router, a recorder each
    "slave": slave_scaling,  # the tick against 1, 4, 16 obstacles (true distances, 30 Hz per-link points)
}


def bench_scaling() -> dict:
    return {"scaling": [row for rows in SCALING.values() for row in rows()]}


WORKLOADS: dict[str, Callable[[], dict]] = {
    "networks": bench_networks,
    "mcap": bench_mcap,
    "receive": bench_receive,
    "slave": bench_slave_tick,
    "kinematic": bench_kinematic,
    "sim": bench_sim,
    "perception": bench_perception,
    "record": bench_record,
    "codec": bench_codec,
    "scaling": bench_scaling,
}
DEFAULT_WORKLOADS = [n for n in WORKLOADS if n != "scaling"]  # the scaling table is long: asked for by name


def run(names: list[str] | None = None, progress: Callable[[str], None] | None = None) -> dict:
    out: dict = {}
    for name in names or DEFAULT_WORKLOADS:
        if progress:
            progress(name)
        out.update(WORKLOADS[name]())
    if "slave_tick_us" in out and "memory_floor_us" in out:
        # issue 18's target is <= 1.1: judge the ratio, the floor moves with the neighbours
        out["slave_tick_floor_ratio"] = out["slave_tick_us"] / out["memory_floor_us"]
    if "record_msgs_per_s" in out and "mcap_write_msgs_per_s" in out:
        # issue 18's target is >= 0.4: the recorder against the mcap library's writer alone
        out["record_mcap_ratio"] = out["record_msgs_per_s"] / out["mcap_write_msgs_per_s"]
    return out
