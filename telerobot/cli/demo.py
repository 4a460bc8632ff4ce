"""`telerobot demo`: the whole system as separate processes over Zenoh, start to finish."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from common.errors import ConfigError, TelerobotError

DESCRIPTION = """\
Run the demo deployment on this machine: a Zenoh router on a private loopback port, the
recorder, the slave (MuJoCo Baxter, 1 kHz, the paper's two-level controller), the
perception process (synthetic Kinect, 30 Hz) and the master (scripted operator input),
each as its own OS process. The default scenario `demo` moves an object between A and B
with an unknown 1.3 kg payload while an obstacle comes into the arm's way and leaves.

Shows a live status line, stops every process at the end (or on Ctrl-C), and prints a
summary table: end-effector error, true minimum distance, contacts, envelope
violations, the slave's and perception's loop rate and late ticks, one-way latency per
topic, messages recorded and sequence gaps. Writes
OUT/demo-<time>.mcap and the report folder OUT/demo-<time>/ (figures, metrics.json,
report.md, process logs). With a display, `telerobot view` opens too (--no-view: not).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run master, perception, slave and recorder as processes; print a summary",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="demo", help="built-in name or .toml path (default demo)")
    p.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a scenario key (repeatable), e.g. --set duration_s=10",
    )
    p.add_argument("--out", metavar="DIR", default="recordings", help="output folder (default recordings)")
    p.add_argument("--port", type=int, default=0, help="loopback port of the demo's router (default: a free one)")
    p.add_argument(
        "--startup-timeout",
        type=float,
        default=180.0,
        metavar="S",
        help="longest wait for the nodes' first slave/state and perception/collision [s]",
    )
    view = p.add_mutually_exclusive_group()
    view.add_argument("--view", dest="view", action="store_true", default=None, help="open the 3-D view")
    view.add_argument("--no-view", dest="view", action="store_false", help="do not open the 3-D view")
    p.add_argument("--quiet", "-q", action="store_true", help="no live status line")
    p.set_defaults(func=run)


def _status(st, holds: int) -> str:
    import numpy as np

    err = float(np.linalg.norm(st.x_d - st.x_e)) * 1000.0
    d = "  -  " if st.d >= 9.99 else f"{st.d:5.3f}"
    return (
        f"\r  t {st.t:6.1f} s   |x_d-x_e| {err:6.1f} mm   d {d} m   alpha {st.alpha:4.2f}   "
        f"holds {holds}{'  HOLDING' if st.holding else '         '}"
    )


def run(args: argparse.Namespace) -> int:
    from common import scenario as scenarios
    from common.netconfig import NetConfig
    from common.zenoh_bus import ZenohBus, with_ingress_limits
    from telerobot.runtime.launcher import ChildFailed, Launcher, free_port, wait_port
    from telerobot.runtime.warmup import warm_up

    sc = scenarios.load(args.scenario, args.overrides)  # ConfigError -> exit 2 before anything starts

    def terminate(signum, _frame):  # SIGTERM (kill, a supervisor, a CI timeout) stops like Ctrl-C
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    if sc.section("master").get("input", "none") in ("none", "keyboard"):
        raise ConfigError(f"scenario {args.scenario!r} needs a scripted [master] input for the demo")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out)
    rec_path = out / f"demo-{stamp}.mcap"
    report_dir = out / f"demo-{stamp}"
    port = args.port or free_port()
    router = f"tcp/127.0.0.1:{port}"
    client = ["--mode", "client", "--connect", router]
    scen = ["--scenario", args.scenario, *sum((["--set", o] for o in args.overrides), [])]
    launcher = Launcher(report_dir / "logs")
    show = not args.quiet and sys.stderr.isatty()

    def say(m: str) -> None:
        print(m, file=sys.stderr, flush=True)

    say(f"telerobot demo: scenario {sc.name} ({sc.duration_s:g} s), router {router}, recording {rec_path}")
    interrupted = False
    holds = 0
    bus = None
    perceiving = sc.section("perception").get("source", "kinect") == "kinect"
    say("  preparing the numerical kernels (compiled on the first run, then cached) ...")
    warm_up(sc, perception=perceiving)  # Ctrl-C here: nothing started, nothing to stop
    try:
        r = launcher.start("router", ["router", "--listen", router])
        if not wait_port(port, 30.0, r.alive):
            raise ChildFailed(f"the router did not come up on {router}:\n" + launcher.tail("router"))
        launcher.start("recorder", ["record", "--out", str(rec_path), *scen, *client])
        # each loop's own figures (rate, late ticks), written at its exit, for the summary
        launcher.start("slave", ["slave", *scen, "--metrics", str(_loop_metrics(report_dir, "slave")), *client])
        if perceiving:
            launcher.start(
                "perception", ["perception", *scen, "--metrics", str(_loop_metrics(report_dir, "perception")), *client]
            )
        # progress and readiness need a few states a second, not 1 kHz: Zenoh drops the
        # rest before they cost this process (and the 2 cores the nodes share) a callback
        bus = ZenohBus.open(
            with_ingress_limits(
                NetConfig(mode="client", connect=(router,), listen=()),
                {"slave/state": 20.0, "perception/collision": 20.0},
            )
        )
        state = bus.subscribe("slave/state", mode="latest")
        events = bus.subscribe("slave/event", mode="fifo")
        # the operator starts once the arm is live and (with perception) sees: a master
        # moving while the slave holds for its first collision points would make x_d jump
        ready = {"slave/state": state}
        if perceiving:
            ready["perception/collision"] = bus.subscribe("perception/collision", mode="latest")
        say("  starting the nodes ...")
        t0 = time.monotonic()
        waiting = dict(ready)
        while waiting:
            _check(launcher)
            waiting = {t: s for t, s in waiting.items() if not s.take()}
            if waiting and time.monotonic() - t0 > args.startup_timeout:
                raise ChildFailed(
                    f"no {' or '.join(waiting)} within {args.startup_timeout:.0f} s; see {launcher.log_dir}"
                )
            time.sleep(0.05)
        launcher.start("master", ["master", *scen, "--keep-running", *client])
        if args.view or (args.view is None and os.environ.get("DISPLAY")):
            launcher.start("view", ["view", *client])
        elif args.view is None:
            say(
                f"  no display: watch later with `telerobot render {rec_path} --out DIR`, "
                f"or live from a desktop with `telerobot view --mode client --connect {router}`"
            )
        last = None
        while last is None or last.t < sc.duration_s:
            _check(launcher)
            got = state.take()
            if got:
                last = got[-1]
            holds += sum(1 for e in events.take() if e.kind == "hold")
            if show and last is not None:
                sys.stderr.write(_status(last, holds))
                sys.stderr.flush()
            time.sleep(0.2)
    except KeyboardInterrupt:
        interrupted = True
        say("\n  interrupted: stopping every process and finishing the recording")
    finally:
        if show:
            sys.stderr.write("\n")
        if bus is not None:
            bus.close()
        codes = launcher.stop(["master", "view", "perception", "slave"])
        codes.update(launcher.stop(["recorder"]))
        codes.update(launcher.stop(["router"]))
        launcher.kill_all()
    return _summary(rec_path, report_dir, codes, interrupted, say)


def _check(launcher) -> None:
    from telerobot.runtime.launcher import ChildFailed

    for c in launcher.dead():
        raise ChildFailed(f"the {c.name} process exited early (status {c.proc.returncode}):\n" + launcher.tail(c.name))


def _loop_metrics(report_dir: Path, node: str) -> Path:
    """Where a node's --metrics file goes: its log folder in the report."""
    return report_dir / "logs" / f"{node}-metrics.json"


def _loop_figures(path: Path) -> str:
    """'997.3 Hz, 72 of 24,224 ticks late (0.30 %)' from a node's --metrics file, or ''. Late:
    started more than a period after its deadline, or skipped (common.realtime). A skipped
    tick never ran but had a deadline: it counts in both, or a stalled loop would show more
    late ticks than ticks."""
    try:
        m = json.loads(path.read_text())
        hz, late = float(m["achieved_hz"]), int(m["deadline_misses"])
        skipped = int(m.get("skipped_ticks", 0))
        due = int(m["ticks"]) + skipped
    except (OSError, ValueError, KeyError, TypeError):  # the node died first: its log says why
        return ""
    line = f"{hz:.1f} Hz, {late:,} of {due:,} ticks late ({100 * late / max(due, 1):.2f} %)"
    return line + (f", {skipped:,} of them skipped" if skipped else "")


def _summary(rec_path: Path, report_dir: Path, codes: dict, interrupted: bool, say) -> int:
    from common.recording import read_recording
    from telerobot.analysis.latency import latency_stats
    from telerobot.cli.report import write_report

    if not rec_path.exists():
        raise TelerobotError(f"the recorder wrote no file ({rec_path}); see {report_dir / 'logs'}")
    m = write_report(rec_path, report_dir)
    lat = latency_stats(read_recording(rec_path))
    (report_dir / "latency.json").write_text(json.dumps(lat, indent=2, sort_keys=True))
    rows = [
        (
            "end-effector error rms / max",
            f"{1000 * m.get('ee_error_rms_m', float('nan')):.1f} / "
            f"{1000 * m.get('ee_error_max_m', float('nan')):.1f} mm",
        ),
        ("true minimum distance", f"{m['min_distance_m']:.3f} m" if "min_distance_m" in m else "no obstacle"),
        ("contacts (sim steps)", str(m.get("contacts", "n/a"))),
        (
            "envelope violations",
            f"{m.get('envelope_violations', 'n/a')} (max |e|/rho {m.get('envelope_ratio_max', 0):.2f})",
        ),
        ("waypoints reached", str(m.get("waypoints_reached", "n/a"))),
        ("holds", str(m.get("holds", 0))),
    ]
    for node in ("slave", "perception"):
        loop = _loop_figures(_loop_metrics(report_dir, node))
        if loop:
            rows.append((f"{node} loop", loop))
    for topic in ("master/command", "perception/collision", "slave/state", "world/state"):
        if topic in lat:
            s = lat[topic]
            rows.append((f"latency {topic}", f"p50 {s['p50_ms']:.2f}  p99 {s['p99_ms']:.2f}  max {s['max_ms']:.2f} ms"))
    total = sum(m.get("messages", {}).values())
    gaps = sum(m.get("seq_gaps", {}).values())
    rows.append(("messages recorded / seq gaps", f"{total} / {gaps}"))
    width = max(len(k) for k, _ in rows)
    print(f"\ntelerobot demo summary ({'interrupted' if interrupted else 'complete'}):")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    print(f"\nrecording  {rec_path}\nreport     {report_dir}/report.md")
    bad = {k: v for k, v in codes.items() if v not in (0, -2, 130)}
    if bad:
        say(f"telerobot demo: processes exited with errors: {bad}; logs in {report_dir / 'logs'}")
    return 130 if interrupted else (1 if bad else 0)
