"""What the node process commands (`telerobot slave`, `telerobot perception`) share:
their flags, the scenario they load and the loop that serves a node on Zenoh.

The scenario gives the node its configuration and its ``[delay]`` table; the delays of
the topics this process subscribes to are applied here, on reception
(:class:`common.delay.DelayedBus`), so each topic is delayed exactly once.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import threading
from pathlib import Path

from common.errors import ConfigError

log = logging.getLogger(__name__)


def add_node_arguments(p: argparse.ArgumentParser, default_scenario: str = "idle") -> None:
    """Flags shared by `telerobot slave` and `telerobot perception`."""
    from common import scenario as scenarios
    from common.netconfig import add_connection_args

    g = p.add_argument_group("scenario")
    g.add_argument(
        "--scenario",
        metavar="NAME",
        default=default_scenario,
        help=f"built-in name or .toml path (default {default_scenario}); built-ins: "
        + ", ".join(scenarios.builtin_names()),
    )
    g.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a scenario key, e.g. --set perception.source=truth (repeatable)",
    )
    g.add_argument(
        "--delay",
        metavar="TOPIC=MS[,JITTER_MS[,LOSS]]",
        action="append",
        default=[],
        help="inject delay/jitter/loss on a received topic, e.g. master/command=50,5,0.01 "
        "(overrides the scenario's [delay] for that topic; repeatable)",
    )
    r = p.add_argument_group("run")
    r.add_argument(
        "--duration",
        metavar="S",
        type=float,
        default=None,
        help="stop after S seconds of wall time (default: until Ctrl-C/SIGTERM)",
    )
    r.add_argument(
        "--metrics",
        metavar="FILE",
        default=None,
        help="write the run's metrics JSON here, every --metrics-every-s while running (atomically: a killed "
        "process leaves the last one) and at exit",
    )
    r.add_argument(
        "--metrics-every-s", metavar="S", type=float, default=5.0, help="how often --metrics FILE is rewritten [s]"
    )
    r.add_argument("--heartbeat-hz", type=float, default=2.0, help="heartbeat rate [Hz] (default 2)")
    add_realtime_arguments(r)
    add_connection_args(p)


def add_realtime_arguments(group) -> None:
    """--cpu-policy: where the loop runs (common.scheduling); shared with `telerobot master`."""
    from common.scheduling import POLICIES

    group.add_argument(
        "--cpu-policy",
        choices=POLICIES,
        default="auto",
        help="auto (default): the slave's loop thread on the last CPU with SCHED_FIFO where permitted, "
        "and on 4+ CPUs every other thread off that CPU; isolate: that even on 2-3 CPUs; off: leave "
        "scheduling to the OS",
    )


def load_scenario(args):
    from common import scenario as scenarios

    return scenarios.load(args.scenario, args.overrides)


def received_links(node, table: dict, specs) -> dict:
    """The injected delays (a scenario's [delay] table, then --delay SPECS) on the topics
    ``node`` receives; the others are delayed by their own receivers. ConfigError on a bad
    spec, before any bus is opened."""
    from common import delay

    links = delay.links_from(table, specs)
    wanted = {s.topic for s in node.subscriptions()}
    return {t: s for t, s in links.items() if t in wanted}


def open_node_bus(net, node, links: dict, seed: int):
    """Zenoh for ``node`` (its subscriptions), with ``links`` delayed. Use it in a with
    block: host.run closes the bus too, but a Ctrl-C before it installed its handlers does
    not get there, and an open Zenoh session holds the interpreter's exit for ~30 s."""
    from common import delay
    from common.zenoh_bus import open_bus

    return delay.wrap(open_bus(net, subscriptions=node.subscriptions()), links, seed=seed)


def serve_node(node, args, scenario, *, name: str) -> int:
    """Host ``node`` on Zenoh (with the injected delays) until stopped; print a summary."""
    from common import delay
    from common.netconfig import NetConfig
    from common.realtime import RealtimeHost

    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be > 0 seconds, got {args.duration!r}")
    links = received_links(node, scenario.section("delay"), args.delay)
    net = scenario_robot(NetConfig.from_args(args), args, scenario)
    if args.metrics and not args.metrics_every_s > 0:
        raise ConfigError(f"--metrics-every-s must be > 0 seconds, got {args.metrics_every_s!r}")
    out = MetricsFile(Path(args.metrics), {"scenario": scenario.name}) if args.metrics else None
    try:
        with open_node_bus(net, node, links, scenario.seed) as bus:
            host = RealtimeHost(
                node,
                bus,
                duration_s=args.duration,
                heartbeat_hz=args.heartbeat_hz,
                cpu_policy=args.cpu_policy,
                snapshot_s=args.metrics_every_s if out else 0.0,
                on_snapshot=out.submit if out else None,
            )
            print(
                f"telerobot {name}: scenario {scenario.name} at {node.rate_hz:g} Hz ({net.describe()})"
                + (f", delay {', '.join(f'{t}={s.ms:g}ms' for t, s in links.items())}" if links else "")
                + "; Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            metrics = host.run()  # RoleTaken (exit 3): another node holds the role, or took it over
    finally:
        if out is not None:
            out.close()
    metrics["scenario"] = scenario.name
    if isinstance(bus, delay.DelayedBus):
        metrics["injected_delay"] = bus.stats()
    if out is not None:
        out.write(metrics)
    nm = metrics.get("node_metrics", {})
    print(
        f"telerobot {name}: stopped ({metrics['stop_reason']}) after {metrics['ticks']} ticks, "
        f"{metrics['achieved_hz']:.1f} Hz, {metrics['overruns']} overruns, "
        f"{metrics['deadline_misses']} deadline misses"
        + (f", holds {nm['holds']}" if "holds" in nm else "")
        + _rejections(metrics),
        file=sys.stderr,
        flush=True,
    )
    return 0


def _rejections(metrics: dict) -> str:
    """ ", rejected 12 (not msgpack 10, future stamp 2), 3 from other publishers" or ""."""
    rej = metrics.get("rejected", {})
    other = sum(s.get("other", 0) for s in metrics.get("subscriptions", {}).values())
    out = ""
    if rej:
        out += f", rejected {sum(rej.values())} (" + ", ".join(f"{r} {n}" for r, n in sorted(rej.items())) + ")"
    if other:
        out += f", {other} from publishers not followed"
    return out


def scenario_robot(net, args, scenario):
    """``net`` for the scenario's robot, unless the user typed --robot (what is typed wins)."""
    robot = str(scenario.tree.get("robot", net.robot))
    if "robot" in getattr(args, "explicit", ()) or robot == net.robot:
        return net
    return dataclasses.replace(net, robot=robot)


class MetricsFile:
    """``--metrics FILE``: rewritten atomically (a temporary file renamed over it), from a
    thread of its own so the loop never waits for the disk; ``extra`` is added to every
    snapshot. A snapshot that arrives while the last is still being written replaces it."""

    def __init__(self, path: Path, extra: dict) -> None:
        self.path = path
        self.extra = extra
        path.parent.mkdir(parents=True, exist_ok=True)
        self._pending: dict | None = None
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="metrics-file", daemon=True)
        self._thread.start()

    def submit(self, metrics: dict) -> None:
        with self._cond:
            self._pending = metrics
            self._cond.notify()

    def write(self, metrics: dict) -> None:
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        tmp.write_text(
            json.dumps({**metrics, **self.extra, "partial": metrics.get("stop_reason") is None}, indent=2, default=str)
        )
        os.replace(tmp, self.path)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._pending is None:
                    return
                m, self._pending = self._pending, None
            try:
                self.write(m)
            except OSError as exc:  # a full disk must not stop the node: say so and go on
                log.warning("cannot write %s: %s", self.path, exc)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=10)
