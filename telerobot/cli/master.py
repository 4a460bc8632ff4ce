"""`telerobot master`: the operator process over Zenoh (keyboard or scripted input),
and `telerobot master --match`: Monte Carlo workspace matching of (1)."""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
import threading

from common.errors import ConfigError

log = logging.getLogger(__name__)

EXIT_USAGE = 2
SCRIPTED = ("ellipse", "line", "waypoints", "hold", "file")
FRONT_REGION = ((0.35, -0.85, -0.25), (0.95, 0.05, 0.45))  # [m] task box in front of the right arm

DESCRIPTION = """\
The master (operator) process: reads an input device, maps the stylus tip x_m [mm] to the
end-effector target x_d [m] by (1) x_d = R_z(beta)(S_m x_m + T_m), clamps it to the arm's
reachable workspace and publishes master/command at --rate-hz over Zenoh. It starts from
the arm's current end effector (first slave/state) with a smooth approach.

--input keyboard (default) turns the terminal into a haptic-device stand-in:
  a/d or left/right  -x/+x     s/w or down/up  -y/+y     f/r  -z/+z   (device axes, --step-mm per press)
  -/+  halve/double the step   space  enable/disable (disabled: the arm holds)
  h    back to the start       q or Ctrl-D  quit   (Ctrl-C also exits cleanly)
with a live status line from slave/state: EE error |x_d - x_e|, obstacle distance d
("no obstacle" when none is seen), alpha, what the slave does with the commands ("link
ok" only while it follows them; "holding", "resuming", "not following: enable off",
"slave in hold mode" for a slave whose scenario has no operator input) and the age of the
last slave/state ("link STALE" after 0.15 s).

Scripted inputs (robot frame, metres): ellipse (paper (53)), line P1->P2 (minimum-jerk),
waypoints (A<->B back and forth with --dwell-s), hold, file (CSV: header t,x_mm,y_mm,z_mm or
t,x_m,y_m,z_m). A scripted input with an end exits when it is done (--keep-running: hold).
Their status line goes to stderr: redrawn in place on a terminal, otherwise one line
each time what the slave does changes.
"""


def _vec(n: int):
    def parse(text: str) -> list[float]:
        try:
            vals = [float(v) for v in text.replace(";", ",").split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {n} comma-separated numbers") from None
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {n} comma-separated numbers, got {len(vals)}")
        return vals

    return parse


def add_arguments(p: argparse.ArgumentParser) -> None:
    from common.netconfig import add_connection_args
    from master.config import INPUTS

    g = p.add_argument_group("input")
    g.add_argument(
        "--scenario",
        metavar="NAME",
        default=None,
        help="take the input from a scenario's [master] table (built-in name or .toml path), "
        "e.g. the scenario the slave runs; a flag below that you give wins over the table",
    )
    g.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a scenario key with --scenario, e.g. --set master.period_s=3",
    )
    g.add_argument(
        "--input",
        choices=[i for i in INPUTS if i != "none"],
        default="keyboard",
        help="input device (default: keyboard)",
    )
    g.add_argument("--rate-hz", type=float, default=100.0, help="command rate [Hz] (default 100)")
    g.add_argument(
        "--delay",
        metavar="TOPIC=MS[,JITTER_MS[,LOSS]]",
        action="append",
        default=[],
        help="inject delay/jitter/loss on what the master receives, e.g. slave/state=50,5 (the feedback path; "
        "overrides the --scenario's [delay] for that topic; repeatable)",
    )
    g.add_argument("--period-s", type=float, default=2.5, help="ellipse period [s] (default 2.5, as in (53))")
    g.add_argument(
        "--center", type=_vec(3), metavar="X,Y,Z", default=None, help="ellipse centre [m] (default 0.6,-0.4,0.2)"
    )
    g.add_argument(
        "--radii", type=_vec(2), metavar="AX,AY", default=None, help="ellipse semi-axes [m] (default 0.1,0.3)"
    )
    g.add_argument("--cycles", type=int, default=0, help="ellipse/back-and-forth repetitions, 0 = forever (default)")
    g.add_argument(
        "--points",
        type=_vec(3),
        metavar="X,Y,Z",
        action="append",
        default=None,
        help="line/waypoint point [m] (repeatable; line default P1=0.6,-0.2,0.2 P2=0.6,-0.6,0.2)",
    )
    g.add_argument("--move-s", type=float, default=3.0, help="minimum-jerk time per segment [s] (default 3)")
    g.add_argument("--dwell-s", type=float, default=0.0, help="rest at each waypoint [s] (default 0)")
    bf = g.add_mutually_exclusive_group()
    bf.add_argument(
        "--back-and-forth",
        dest="back_and_forth",
        action="store_true",
        default=None,
        help="go back through the points (waypoints default)",
    )
    bf.add_argument("--one-way", dest="back_and_forth", action="store_false", help="one pass (line default)")
    g.add_argument(
        "--point",
        type=_vec(3),
        metavar="X,Y,Z",
        default=None,
        help="hold point [m] (default: the current end effector)",
    )
    g.add_argument("--duration-s", type=float, default=None, help="end the scripted input after this [s]")
    g.add_argument("--file", default=None, help="trajectory CSV for --input file")
    g.add_argument("--step-mm", type=float, default=5.0, help="keyboard step per key press [mm] (default 5)")
    g.add_argument(
        "--start",
        choices=("state", "home", "none"),
        default="state",
        help="start from the slave's end effector (state, default), the workspace home, or jump (none)",
    )
    g.add_argument("--keep-running", action="store_true", help="keep holding after a scripted input ends")
    g.add_argument("--run-for", type=float, default=None, metavar="S", help="stop after S seconds of wall time")
    g.add_argument(
        "--takeover",
        action="store_true",
        help="if another master runs for this robot, take over from it (it stops; both publish a "
        "takeover event) instead of refusing to start (exit status 3)",
    )
    from telerobot.cli.nodes import add_realtime_arguments

    add_realtime_arguments(g)
    m = p.add_argument_group("workspace matching (--match)")
    m.add_argument("--match", action="store_true", help="compute S_m, T_m by Monte Carlo matching and exit")
    m.add_argument("--samples", type=int, default=100_000, help="robot joint samples (default 100000)")
    m.add_argument("--device-samples", type=int, default=20_000, help="device samples (default 20000)")
    m.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    m.add_argument(
        "--region",
        default="front",
        help="robot task region: front (default: x 0.35..0.95, y -0.85..0.05, z -0.25..0.45 m), "
        "all, or X0,Y0,Z0,X1,Y1,Z1 [m]",
    )
    m.add_argument("--voxel-m", type=float, default=0.04, help="voxel edge of the robot volume [m] (default 0.04)")
    m.add_argument("--target-overlap", type=float, default=0.95, help="required overlap fraction (default 0.95)")
    add_connection_args(p)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "master",
        help="the operator process: keyboard or scripted input over Zenoh",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(p)
    p.set_defaults(func=run)


#: config key of each flag a scripted input takes (the scenario's [master] table has the same keys)
FLAG_KEYS = {
    "input": "input",
    "rate_hz": "rate_hz",
    "period_s": "period_s",
    "center": "center",
    "radii": "radii",
    "cycles": "cycles",
    "points": "points",
    "move_s": "move_s",
    "dwell_s": "dwell_s",
    "back_and_forth": "back_and_forth",
    "point": "point",
    "duration_s": "duration_s",
    "file": "file",
    "step_mm": "step_mm",
    "start": "start",
}


def config_from_args(args) -> MasterConfig:  # noqa: F821
    """The master's config: the --scenario's [master] table, if given, with every flag the
    user typed on top of it (what is typed wins, as --set does); without --scenario, the
    flags and their defaults."""
    from master.config import MasterConfig

    typed = getattr(args, "explicit", None)
    if getattr(args, "scenario", None):
        from common import scenario as scenarios

        table = dict(scenarios.load(args.scenario, args.overrides).section("master"))
        for dest, key in FLAG_KEYS.items():
            if typed is not None and dest in typed:
                table[key] = getattr(args, dest)
        if table.get("input", "none") == "none":
            raise ConfigError(
                f'scenario {args.scenario!r} has no operator input ([master] input = "none"); give --input'
            )
        if (typed is not None and "keep_running" in typed) or "exit_when_done" not in table:
            table["exit_when_done"] = not args.keep_running
        return MasterConfig.from_dict(table)
    d = {
        "input": args.input,
        "rate_hz": args.rate_hz,
        "period_s": args.period_s,
        "cycles": args.cycles,
        "move_s": args.move_s,
        "dwell_s": args.dwell_s,
        "step_mm": args.step_mm,
        "start": args.start,
        "exit_when_done": not args.keep_running,
    }
    for key in ("center", "radii", "points", "point", "duration_s", "file", "back_and_forth"):
        v = getattr(args, key)
        if v is not None:
            d[key] = v
    return MasterConfig.from_dict(d)


def _received_delays(node, args):
    """(links, seed): the injected delays on the topics the master receives (the scenario's
    [delay] table with --scenario, then --delay), as telerobot.cli.nodes does for the others."""
    from common import scenario as scenarios
    from telerobot.cli.nodes import received_links

    sc = scenarios.load(args.scenario, args.overrides) if getattr(args, "scenario", None) else None
    return received_links(node, sc.section("delay") if sc else {}, args.delay), sc.seed if sc else 0


def run(args) -> int:
    if args.match:
        return run_match(args)
    cfg = config_from_args(args)  # ConfigError: a usage error (exit 2)
    if cfg.input == "keyboard" and not os.isatty(sys.stdin.fileno()):
        print(
            "telerobot master: error: --input keyboard needs an interactive terminal on stdin "
            "(stdin is not a TTY); use a scripted --input (ellipse, line, waypoints, hold, file)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    from common.netconfig import NetConfig
    from common.realtime import RealtimeHost
    from master.node import MasterNode
    from telerobot.cli.nodes import open_node_bus

    net = NetConfig.from_args(args)
    device = None
    if cfg.input == "keyboard":
        from master.keyboard import JogDevice

        device = JogDevice(step_mm=cfg.step_mm)
    node = MasterNode(cfg, device=device)
    links, seed = _received_delays(node, args)  # before the bus: a bad --delay is a usage error
    with open_node_bus(net, node, links, seed) as bus:
        host = RealtimeHost(node, bus, duration_s=args.run_for, takeover=args.takeover, cpu_policy=args.cpu_policy)
        if device is None:
            print(
                f"telerobot master: {cfg.input} input at {cfg.rate_hz:g} Hz ({net.describe()}); Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            with StatusPrinter(node, sys.stderr):
                metrics = host.run()
        else:
            from master.keyboard import KeyboardUI, format_status

            with KeyboardUI(
                device, status=lambda: format_status(node, device), on_quit=lambda: host.request_stop("quit")
            ):
                metrics = host.run()
    nm = metrics.get("node_metrics", {})
    print(
        f"telerobot master: stopped ({metrics.get('stop_reason')}): {nm.get('commands', 0)} commands, "
        f"{nm.get('clamped', 0)} clamped",
        file=sys.stderr,
        flush=True,
    )
    return 0


class StatusPrinter:
    """The slave's status line for scripted inputs (the keyboard UI draws its own): on a
    terminal redrawn in place every ``period_s``; otherwise a line each time what the
    slave does changes (SlaveStatus.link_text), so a log shows every hold and resume."""

    def __init__(self, node, stream, period_s: float = 0.25) -> None:
        self.node = node
        self.stream = stream
        self.period_s = period_s
        self.tty = stream.isatty()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="status", daemon=True)
        self._last = ""

    def __enter__(self) -> StatusPrinter:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._draw()  # the last word: what the slave was doing when the master stopped
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._draw()

    def _draw(self) -> None:
        st = self.node.status
        try:
            if self.tty:
                width = shutil.get_terminal_size((120, 24)).columns - 1
                self.stream.write("\r\x1b[K" + self.node.status_text()[: max(width, 20)])
                self.stream.flush()
                return
            key = "no state" if st is None else st.link_text()
            if key != self._last:
                self._last = key
                print(f"telerobot master: slave status: {self.node.status_text()}", file=self.stream, flush=True)
        except (OSError, ValueError):  # stderr closed under us: nothing to tell
            self._stop.set()


def _region(text: str):
    if text == "all":
        return None, None
    if text == "front":
        return FRONT_REGION
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6:
        raise ConfigError(f"--region {text!r}: choose front, all, or X0,Y0,Z0,X1,Y1,Z1 in metres")
    return tuple(v[:3]), tuple(v[3:])


def run_match(args) -> int:
    import numpy as np

    from master.matching import MatchConfig, monte_carlo_match

    lo, hi = _region(args.region)
    cfg = MatchConfig(
        n_device=args.device_samples,
        n_robot=args.samples,
        seed=args.seed,
        task_min=lo,
        task_max=hi,
        voxel_m=args.voxel_m,
        target_overlap=args.target_overlap,
    )
    show = sys.stderr.isatty()

    def progress(done: int, total: int) -> None:
        if show or done == total:
            print(f"\rFK samples {done}/{total}", end="" if done < total else "\n", file=sys.stderr, flush=True)

    res = monte_carlo_match(cfg, progress=progress if args.samples >= 20_000 else None)
    f = lambda v, p: ", ".join(f"{x:.{p}f}" for x in v)  # noqa: E731
    print(
        f"workspace matching (seed {cfg.seed}, {res.n_device} device samples, {cfg.n_robot} joint samples, "
        f"{res.n_robot} in the region, {res.robot_voxels} voxels of {cfg.voxel_m:g} m)"
    )
    print(
        f"region: {args.region}{'' if lo is None else f' {lo} .. {hi} m'}; device box {cfg.device_size_mm} mm; "
        f"beta = {np.degrees(res.beta_rad):.1f} deg (fixed)"
    )
    print(f"S_m = diag({f(res.s_m, 5)}) [m/mm]")
    print(f"T_m = [{f(res.t_m, 4)}] [m]")
    print(
        f"overlap {res.overlap:.3f} (moment match {res.overlap_moments:.3f}, shrink {res.shrink:.3f}); "
        f"robot volume covered {res.coverage:.3f}"
    )
    print(f"paper's (1) on the same samples: overlap {res.extra['paper_overlap']:.3f}")
    print(
        f"scenario TOML ([master] table): mapping = {{ beta_rad = {res.beta_rad:.6f}, "
        f"s_m = [{f(res.s_m, 6)}], t_m = [{f(res.t_m, 4)}] }}"
    )
    return 0
