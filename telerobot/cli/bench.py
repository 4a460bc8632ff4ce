"""`telerobot bench`: median timings of the hot paths (JSON with --json)."""

from __future__ import annotations

import argparse
import json
import sys

from common.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    from telerobot.analysis.bench import WORKLOADS

    p = sub.add_parser(
        "bench",
        help="measure the hot paths (medians); --json for machine-readable output",
        description=(
            "Median wall times of telerobot's hot paths on this machine: nn_tick_us (one forward "
            "pass + one learning update of the full-size RBF networks, float32 store, the default; "
            "nn_tick_f64_us with a float64 store) against memory_floor_us "
            "(numpy in-place a += b over as many float64 values, measured in the same run), "
            "slave_tick_us (a whole slave tick; slave_tick_obstacle_us with one ball and the true "
            "distance every tick; slave_tick_demo_us the README demo's tick with its ball in the "
            "arm's way and every message encoded; slave_tick_floor_ratio = slave_tick_us / "
            "memory_floor_us when both run), kinematic_tick_us, sim_step_us, "
            "perception_frame_ms and depth_synth_ms (QVGA), record_msgs_per_s (through Zenoh). "
            "--scaling: how cost grows with the work (a table; not in the default run). "
            "Workloads: " + ", ".join(WORKLOADS)
        ),
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--only",
        metavar="NAME",
        action="append",
        default=[],
        help="run only this workload (repeatable, or comma-separated: --only networks,slave)",
    )
    p.add_argument("--scaling", action="store_true", help="the scaling table only (same as --only scaling)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from telerobot.analysis.bench import WORKLOADS, run

    args.only = [n.strip() for item in args.only for n in item.split(",") if n.strip()]
    if args.scaling and "scaling" not in args.only:
        args.only.append("scaling")
    bad = [n for n in args.only if n not in WORKLOADS]
    if bad:
        raise ConfigError(f"unknown workload(s) {', '.join(bad)}; valid: {', '.join(WORKLOADS)}")
    result = run(args.only or None, progress=lambda n: print(f"bench: {n} ...", file=sys.stderr))
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        for k, v in sorted(result.items()):
            if isinstance(v, list) and v and all(isinstance(r, dict) for r in v):
                _print_table(k, v)
            else:
                print(f"{k:24s} {v:.3f}" if isinstance(v, float) else f"{k:24s} {v}")
    return 0


def _print_table(name: str, rows: list[dict]) -> None:
    """Rows of dicts as a text table (the columns of every row, in first-seen order)."""
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    cells = [[f"{r[c]:.3f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print(f"{name}:")
    print("  " + "  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    for row in cells:
        print("  " + "  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))
