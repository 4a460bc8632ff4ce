"""`telerobot experiments`: the paper's section V (A–D, plus the shoulder case S) with and
without each method, in-process, and a results table, on one or both simulated plants
(``--plant rigid,sea``: rigid joints, or Baxter's series-elastic ones, ``sim.actuators``).

Pure orchestration: every run is an ordinary in-process scenario run
(:class:`~telerobot.runtime.inproc.InProcessRuntime` + :func:`~telerobot.analysis.results.finish_run`) in
its own folder ``DIR/<experiment>-<method>-on|off`` (``...-sea`` on the series-elastic
plant) with its recording, metrics.json and figures. Runs are independent and go to a
:class:`~concurrent.futures.ProcessPoolExecutor`. The comparison reads the metrics; the few
measures that ``metrics.json`` lacks (the final posture deviation of D; the slave's tick
time, timed around the slave node's step in the run) are computed here.

Which side is better: lower is better for errors, times, contacts and violations, higher
for distances, ``True`` for "reached" / "falls"; ``"inf"`` (never restored) is worse than
any finite time. A missing value gives ``n/a``. "Better" is information, not a pass/fail.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import signal
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from common.errors import ConfigError

log = logging.getLogger(__name__)

LOWER, HIGHER, TRUE = "lower", "higher", "true"  # which value of a measure is better
RATIO_TARGET_A = 0.3  # last-cycle RMS with / without neural learning, target <= this
RESTORE_TARGET_S = 5.0  # [s] restoration within this after the obstacle left
EE_DEVIATION_TARGET_M = 0.01  # [m] issue #4: the end effector held to 1 cm while avoiding


# ================================================================= what the suite runs
@dataclass(frozen=True)
class Measure:
    """One row of the table: a metric key (or a derived key), its sense and a target."""

    key: str
    label: str
    sense: str  # LOWER | HIGHER | TRUE
    target: str = ""  # what the paper / issue asks of the run with the method, shown as text
    resolution: float = 0.0  # values closer than this (the key's unit) are "equal"


@dataclass(frozen=True)
class Experiment:
    """One comparison: a scenario run with ``switch`` true and false."""

    id: str  # "A", "C-truth", ...
    group: str  # the letter --only selects
    title: str
    scenario: str
    switch: str  # scenario key toggled, e.g. controller.neural
    method: str  # what the switch turns on, for the table
    slug: str  # folder name part: A-neural-on
    measures: tuple[Measure, ...]
    claim: str  # what the paper says, one paragraph
    quick_s: float  # duration with --quick [s]
    overrides: tuple[str, ...] = ()  # fixed extra overrides of this experiment
    figures: tuple[str, ...] = ()  # figures to embed (file names in the run folders)
    note: str = ""  # why a row may not go the paper's way in this plant, shown under Measured
    sea_note: str = ""  # the same for the series-elastic plant


# shared by the experiments that compare the same method on different set-ups
TRANSFORM_MEASURES = (
    # 0.1 mrad: B's transformed run swings 2e-7 rad past zero, integration noise, not overshoot
    Measure("overshoot_rad", "overshoot (swing of e_i past zero) [rad]", LOWER, resolution=1e-4),
    Measure("settling_time_s", "settling time (5 %) [s]", LOWER),
    Measure("tracking_error_max_rad", "max |e_i| while tracking, after the start transient [rad]", LOWER),
    Measure("envelope_violations", "envelope violations |e_i| ≥ ρ, declared envelope [samples]", LOWER, "0"),
    Measure("envelope_ratio_max", "max |e_i|/ρ, declared envelope", LOWER, "< 1"),
    # the paper's rho(t) (28): the declared envelope is relaxed while a torque saturates
    Measure("envelope_violations_paper", "envelope violations |e_i| ≥ ρ(t) of (28) [samples]", LOWER),
    Measure("envelope_ratio_max_paper", "max |e_i|/ρ(t) of (28)", LOWER),
    Measure("envelope_relax_max", "largest relaxation of the declared envelope [rad]", LOWER, resolution=1e-6),
)
AVOIDANCE_MEASURES = (
    Measure("contacts", "contacts [sim steps]", LOWER, "0"),
    Measure("min_distance_m", "min arm–obstacle distance [m]", HIGHER, "> 0"),
    Measure("waypoints_reached", "A and B reached", TRUE, "yes"),
)


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "A",
        "A",
        "Neural learning (paper V-A, Figs. 10–15)",
        "neural_learning",
        "controller.neural",
        "RBF neural learning",
        "neural",
        (
            Measure("cycle_rms_last", "last-cycle RMS joint error [rad]", LOWER),
            Measure("cycle_rms_first", "first-cycle RMS joint error [rad]", LOWER),
            Measure("cycle_rms_falls", "cycles whose RMS fell below the previous one", HIGHER),
            Measure("cycle_rms_ratio", "last-cycle RMS ratio with/without", LOWER, f"≤ {RATIO_TARGET_A}"),
        ),
        "Following the ellipse (53) with an unknown 1.3 kg payload, the controller without neural "
        "learning keeps a large joint error (Fig. 11); with learning the compensation torque T_NN grows "
        "from zero, the weights converge, and the joint errors 'reduce quickly and become satisfactory "
        "after a few cycles' (Fig. 14).",
        quick_s=11.0,
        figures=("joint_errors.png", "tau_nn.png"),
        sea_note="Before the slave kept its own envelope on the target (controller.envelope), A on the "
        "series-elastic plant fell for seven cycles, then rose by a few percent a cycle (2.78 … 1.32, "
        "1.35, 1.39, 1.44 mrad): the learnt T_NN stepped by up to 15 N m between ticks with the 100 Hz "
        "command steps and the joints' torque loops, which answer a step with (1 + K_p) times it, asked "
        "the motors for more than the effort limit (~2900 clipped ticks in 26 s). Since the envelope "
        "(speed and acceleration limits, a command's velocity carried on between commands) the run "
        "falls every cycle (2.84 … 1.07 mrad), also with its 20 ms filter off; which of the limits "
        "makes the difference was not isolated.",
    ),
    Experiment(
        "B",
        "B",
        "Tracking performance (paper V-B, Fig. 16)",
        "tracking",
        "controller.error_transform",
        "error transformation",
        "transform",
        TRANSFORM_MEASURES,
        "On the line P1 → P2, without the error transformation the overshoot is 'much larger' and the "
        "settling time 'much longer'; with it the joint error 'never exceeds the performance requirement' "
        "ρ(t) (δ = 1, ρ0 = 0.15, ρ∞ = 0.02, p = 1.5) during the transient (Fig. 16 b, d).",
        quick_s=4.0,
        figures=("envelope.png",),
        note="The weights start at zero (M̂ = 0), so each joint starts as the loop "
        "ë = −(k2/M)(ė + K_p e) − θ̈_d, with K_p = k1 without the transformation and ≈ 2k1 + p "
        "with it (the linearised (30)). The default k2 make the transformed loop about critically "
        "damped at B's start posture, ζ_i = ½√(k2_i/(M_ii K_p)) ≥ 0.91 (M_ii from Pinocchio; a "
        "test keeps this true), and so the baseline overdamped (ζ_i ≥ 1.38): neither error swings "
        "past zero here (both under 10⁻⁶ rad), and the overshoot row is a tie. With shared "
        "gains ζ_i is always lower with the transformation (K_p > k1), so in the linearised "
        "loop of this rigid plant the baseline cannot swing further past zero than the "
        "transformed loop. The paper's baseline overshoot on "
        "the real Baxter comes from what this plant lacks (an unmodelled load, friction; the "
        "series-elastic plant, `--plant sea`, does not produce it either); B-payload is the comparison where the plain loop meets an "
        "unmodelled load, and there its overshoot is the larger. The transformation's faster "
        "position loop gives the shorter settling and, along the line, the smaller tracking error.",
        sea_note="Measured on the series-elastic plant (docs/decisions.md, Dynamic level): the "
        "transformed run swings S0 past zero by 4.8 mrad (5 % of e(0)) at t = 0.17 s, the baseline "
        "not at all. The springs' torque loop (slowest pole 12 Hz on S0-E1) lags the command and "
        "takes damping from both loops; the transformed one, at ζ ≥ 0.91 on the rigid plant, dips "
        "below critical, the baseline (ζ ≥ 1.38, K_p = k1 with the same k2) stays overdamped. So "
        "with shared gains the SEA plant does not make the baseline overshoot more either: the "
        "paper's Fig. 16 baseline must differ in gains or meet what neither plant models "
        "(friction, backlash). With the unknown load (B-payload) the transformation's overshoot is "
        "the smaller on both plants.",
    ),
    Experiment(
        "B-payload",
        "B",
        "Tracking with an unknown 1.3 kg payload and no neural learning",
        "tracking",
        "controller.error_transform",
        "error transformation",
        "transform",
        TRANSFORM_MEASURES,
        "Not in the paper: B with the networks off and a payload the controller does not know, so the "
        "plain loop has a steady error; the transformation alone must keep e inside ρ(t) (Lemma 2).",
        quick_s=4.0,
        overrides=("sim.payload_kg=1.3", "controller.neural=false"),
        figures=("envelope.png",),
    ),
    Experiment(
        "C",
        "C",
        "Collision avoidance, Kinect perception (paper V-C, Figs. 17–19)",
        "collision_avoidance",
        "controller.avoidance",
        "collision avoidance",
        "avoidance",
        AVOIDANCE_MEASURES,
        "Moving an object between A and B, without avoidance the elbow 'collides with the obstacle and "
        "consequently cannot fulfil the task'; with avoidance the arm 'can adjust its posture to avoid the "
        "obstacle and [is] able to complete the task'.",
        quick_s=9.0,
        figures=("distance_alpha.png", "posture_series.png"),
    ),
    Experiment(
        "C-truth",
        "C",
        "Collision avoidance, true obstacle geometry (perception.source = truth)",
        "collision_avoidance",
        "controller.avoidance",
        "collision avoidance",
        "avoidance",
        AVOIDANCE_MEASURES,
        "Same as C with the collision points taken from the simulator instead of the synthetic Kinect, "
        "separating the controller from the perception pipeline.",
        quick_s=9.0,
        overrides=("perception.source=truth",),
        figures=("distance_alpha.png",),
    ),
    Experiment(
        "D",
        "D",
        "Restoration (paper V-D, Fig. 20)",
        "restoration",
        "controller.restoration",
        "posture restoration",
        "restoration",
        (
            Measure(
                "restore_time_s", "restore time after the obstacle left [s]", LOWER, f"finite, ≤ {RESTORE_TARGET_S:g}"
            ),
            Measure("posture_deviation_final_rad", "final posture deviation max|q − q_p| [rad]", LOWER),
            # a bound, not a gain of restoration: moving back to the posture costs a little
            # EE motion that the run without restoration does not make
            Measure(
                "ee_deviation_max_m",
                "EE deviation while the obstacle is near [m]",
                LOWER,
                f"≤ {EE_DEVIATION_TARGET_M:g}",
            ),
            Measure("contacts", "contacts [sim steps]", LOWER, "0"),
        ),
        "With the end effector held, the elbow moves away from the approaching obstacle with 'nearly no "
        "change of the end-effector's position'; 'when the obstacle moves away, the manipulator "
        "automatically restores back to its previous posture'.",
        quick_s=12.0,
        figures=("distance_alpha.png", "posture_series.png"),
    ),
    Experiment(
        "S",
        "S",
        "Obstacle near the shoulder (dimension reduction (9)–(10))",
        "shoulder",
        "controller.avoidance",
        "collision avoidance",
        "avoidance",
        (
            Measure("contacts", "contacts [sim steps]", LOWER, "0"),
            Measure("min_distance_m", "min arm–obstacle distance [m]", HIGHER, "> 0"),
        ),
        "Not an experiment of the paper: an obstacle close to the upper arm, where only two joints lie "
        "above the collision point, so J_o has rank 2; the dimension reduction keeps the avoidance "
        "solvable (paper IV-B).",
        quick_s=8.0,
        figures=("distance_alpha.png",),
    ),
)

GROUPS = tuple(dict.fromkeys(e.group for e in EXPERIMENTS))  # A B C D S


def select(only: str | list[str] | None) -> list[Experiment]:
    """Experiments named by ``--only`` (letters A,B,C,D,S or ids like C-truth); all if empty."""
    if not only:
        return list(EXPERIMENTS)
    names = [s.strip() for s in (only.split(",") if isinstance(only, str) else only) if s.strip()]
    ids = {e.id.lower() for e in EXPERIMENTS}
    bad = [n for n in names if n.lower() not in ids and n.upper() not in GROUPS]
    if bad:
        raise ConfigError(
            f"--only {','.join(bad)}: unknown experiment; valid: {','.join(GROUPS)} "
            f"(or {', '.join(e.id for e in EXPERIMENTS)})"
        )
    want = {n.lower() for n in names}
    return [e for e in EXPERIMENTS if e.id.lower() in want or e.group.lower() in want]


PLANTS = ("rigid", "sea")  # sim.actuators


def parse_plants(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """``--plant``: rigid, sea, both, or a comma list; in PLANTS order, no repeats."""
    names = [s.strip().lower() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    names = [p for n in names for p in (PLANTS if n == "both" else (n,))]
    bad = [n for n in names if n not in PLANTS]
    if bad or not names:
        raise ConfigError(f"--plant {','.join(bad) or text!r}: choose rigid, sea, both (or rigid,sea)")
    return tuple(p for p in PLANTS if p in names)


@dataclass(frozen=True)
class RunSpec:
    """One run of one experiment, method on or off, on one plant; picklable for the worker."""

    experiment: str
    on: bool
    scenario: str
    overrides: tuple[str, ...]
    out_dir: str
    figures: bool = True
    plant: str = "rigid"

    @property
    def name(self) -> str:
        return Path(self.out_dir).name


def run_name(e: Experiment, on: bool, plant: str = "rigid") -> str:
    """The run's folder name: A-neural-on, A-neural-on-sea."""
    return f"{e.id}-{e.slug}-{'on' if on else 'off'}" + ("" if plant == "rigid" else f"-{plant}")


def plan(
    experiments: list[Experiment],
    out: Path,
    quick: bool = False,
    overrides: tuple[str, ...] = (),
    figures: bool = True,
    plants: tuple[str, ...] = ("rigid",),
) -> list[RunSpec]:
    """Run specs per plant, method on then off for each experiment. User overrides come last (they win)."""
    specs = []
    for plant in plants:
        for e in experiments:
            for on in (True, False):
                ov = [f"sim.actuators={plant}", *e.overrides, f"{e.switch}={'true' if on else 'false'}"]
                if quick:
                    ov.append(f"duration_s={e.quick_s}")
                specs.append(
                    RunSpec(
                        e.id,
                        on,
                        e.scenario,
                        tuple(ov) + tuple(overrides),
                        str(out / run_name(e, on, plant)),
                        figures,
                        plant,
                    )
                )
    return specs


# ======================================================================== the worker
def derived_from_recording(recording: Path) -> dict[str, Any]:
    """Measures metrics.json lacks: the final posture deviation max|q − q_p| [rad]."""
    import numpy as np

    from common.recording import read_recording

    rec = read_recording(recording)
    out: dict[str, Any] = {}
    if "slave/state" in rec.topics():
        st = rec.series("slave/state")
        if len(st.get("t", [])):
            out["posture_deviation_final_rad"] = float(np.max(np.abs(st["q"][-1] - st["q_p"][-1])))
    return out


def derived_from_metrics(m: dict) -> dict[str, Any]:
    """Measures of one run computed from its metrics (A's cycle RMS summary)."""
    out: dict[str, Any] = {}
    c = m.get("cycle_rms_rad")
    if isinstance(c, list) and c:
        out["cycle_rms_first"] = c[0]
        out["cycle_rms_last"] = c[-1]
        out["cycle_rms_falls"] = f"{sum(1 for a, b in zip(c, c[1:]) if b < a)}/{len(c) - 1}"
    return out


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool


def _time_slave(nodes: list) -> list[int]:
    """Wrap the slave node's step so that each tick's wall time [ns] is appended to the
    returned list (the slave's own work only, not the master's, perception's or the bus's)."""
    ticks: list[int] = []
    for node in nodes:
        if node.name == "slave":
            step = node.step

            def timed(now_ns, inbox, _step=step):
                t0 = time.perf_counter_ns()
                out = _step(now_ns, inbox)
                ticks.append(time.perf_counter_ns() - t0)
                return out

            node.step = timed
    return ticks


def tick_stats(ticks_ns: list[int]) -> dict[str, float]:
    """slave_tick_us: median wall time of a slave tick [µs]; slave_tick_p99_us its 99th percentile."""
    import numpy as np

    if not ticks_ns:
        return {}
    a = np.asarray(ticks_ns, dtype=float) * 1e-3
    return {"slave_tick_us": float(np.median(a)), "slave_tick_p99_us": float(np.percentile(a, 99))}


def run_one(spec: RunSpec) -> dict:
    """Run one spec in this process; never raises (errors are returned for the table)."""
    from common import scenario as scenarios
    from telerobot.analysis.results import finish_run
    from telerobot.runtime.inproc import InProcessRuntime, build_nodes

    t0 = time.perf_counter()
    try:
        sc = scenarios.load(spec.scenario, list(spec.overrides))
        nodes = build_nodes(sc)
        ticks = _time_slave(nodes)
        result = InProcessRuntime(sc, nodes).run(spec.out_dir)
        metrics = finish_run(result, figures=spec.figures)
        slave = result.node_stats.get("slave", {}).get("metrics", {})
        plant = {k: slave[k] for k in ("motor_saturated_steps",) if k in slave}  # the SEA's torque loop clipped
        derived = _clean(
            derived_from_recording(result.recording) | derived_from_metrics(metrics) | tick_stats(ticks) | plant
        )
        Path(spec.out_dir, "derived.json").write_text(json.dumps(derived, indent=2, sort_keys=True))
        return {
            "status": "ok",
            "metrics": metrics,
            "derived": derived,
            "error": None,
            "elapsed_s": time.perf_counter() - t0,
        }
    except Exception as exc:  # reported in the table; the suite goes on
        return {
            "status": "failed",
            "metrics": {},
            "derived": {},
            "elapsed_s": time.perf_counter() - t0,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
        }


# ==================================================================== the comparison
def _num(v: Any) -> float | bool | None:
    """A comparable value: 'inf' → inf, bools kept, 'k/n' → k, anything else unusable → None."""
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return None if math.isnan(v) else float(v)
    if isinstance(v, str):
        s = v.strip().lower()
        if s in ("inf", "+inf", "infinity"):
            return math.inf
        if "/" in s:
            s = s.split("/", 1)[0]
        try:
            f = float(s)
        except ValueError:
            return None
        return None if math.isnan(f) else f
    return None


def better(with_v: Any, without_v: Any, sense: str, resolution: float = 0.0) -> str:
    """'with', 'without', 'equal' (within ``resolution``, or 1e-9 relative) or 'n/a' (a
    side missing or not comparable)."""
    if sense not in (LOWER, HIGHER, TRUE):
        raise ConfigError(f"sense {sense!r}: valid: {LOWER}, {HIGHER}, {TRUE}")
    a, b = _num(with_v), _num(without_v)
    if a is None or b is None:
        return "n/a"
    if sense == TRUE:
        a, b = float(bool(a)), float(bool(b))
    if a == b or (
        math.isfinite(a) and math.isfinite(b) and math.isclose(a, b, rel_tol=1e-9, abs_tol=max(1e-12, resolution))
    ):
        return "equal"
    a_wins = a < b if sense == LOWER else a > b
    return "with" if a_wins else "without"


@dataclass
class Row:
    experiment: str
    plant: str
    method: str
    measure: str
    key: str
    sense: str
    with_value: Any
    without_value: Any
    better: str  # with | without | equal | n/a
    with_better: bool | None  # the method on gives the better value (None: n/a)
    target: str = ""
    target_met: bool | None = None


def _target_met(key: str, v: Any) -> bool | None:
    x = _num(v)
    if x is None:
        return None
    if key == "cycle_rms_ratio":
        return x <= RATIO_TARGET_A
    if key == "restore_time_s":
        return math.isfinite(x) and x <= RESTORE_TARGET_S
    if key == "ee_deviation_max_m":
        return x <= EE_DEVIATION_TARGET_M
    if key in ("envelope_violations", "contacts"):
        return x == 0
    if key == "envelope_ratio_max":
        return x < 1.0
    if key == "min_distance_m":
        return x > 0
    if key == "waypoints_reached":
        return bool(x)
    return None


def _value(run: dict | None, key: str) -> Any:
    if run is None:
        return None
    if run.get("status") != "ok":
        return "FAILED" if run.get("status") == "failed" else str(run.get("status", "not run")).upper()
    return run["derived"].get(key, run["metrics"].get(key))


def rows_for(e: Experiment, on: dict | None, off: dict | None, plant: str = "rigid") -> list[Row]:
    """Table rows of one experiment on one plant from its two run records (either may be missing/failed)."""
    rows = []
    for ms in e.measures:
        if ms.key == "cycle_rms_ratio":
            a, b = _num(_value(on, "cycle_rms_last")), _num(_value(off, "cycle_rms_last"))
            ok = isinstance(a, float) and isinstance(b, float) and b > 0
            w, wo = (a / b if ok else None), (1.0 if ok else None)
        else:
            w, wo = _value(on, ms.key), _value(off, ms.key)
        b = better(w, wo, ms.sense, ms.resolution)
        rows.append(
            Row(
                e.id,
                plant,
                e.method,
                ms.label,
                ms.key,
                ms.sense,
                w,
                wo,
                b,
                None if b == "n/a" else b == "with",
                ms.target,
                _target_met(ms.key, w) if ms.target else None,
            )
        )
    return rows


# ============================================================================ suite
@dataclass
class SuiteConfig:
    """What ``telerobot experiments`` runs."""

    out: Path
    only: tuple[str, ...] = ()  # empty: all of A,B,C,D,S
    quick: bool = False
    jobs: int = field(default_factory=lambda: os.cpu_count() or 1)
    overrides: tuple[str, ...] = ()  # --set, applied to every run after the suite's own
    figures: bool = True
    plants: tuple[str, ...] = ("rigid",)  # sim.actuators of the runs: rigid, sea or both

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self.plants = parse_plants(self.plants)
        if isinstance(self.only, str):
            self.only = tuple(s for s in self.only.split(",") if s.strip())
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ConfigError(f"jobs must be an integer >= 1, got {self.jobs!r}")
        self.overrides = tuple(self.overrides)
        select(list(self.only))  # validate names


@dataclass
class SuiteResult:
    config: SuiteConfig
    experiments: list[Experiment]
    specs: list[RunSpec]
    runs: dict[str, dict]  # spec name -> run record
    rows: list[Row]
    interrupted: bool
    wall_s: float

    @property
    def failed(self) -> list[str]:
        return [n for n, r in self.runs.items() if r.get("status") != "ok"]

    @property
    def exit_code(self) -> int:
        return 130 if self.interrupted else (1 if self.failed else 0)


Event = Callable[[str, RunSpec, dict], None]  # ("started" | "finished", spec, record)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel queued runs and end the pool's own worker processes (by their pids)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # our children only
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def run_suite(config: SuiteConfig, on_event: Event | None = None) -> SuiteResult:
    """Run every selected experiment on and off, write results.md / results.json.

    Ctrl-C (KeyboardInterrupt) stops the pool and still writes the table of what finished.
    Workers are *spawned* (no fork of a process that may hold MuJoCo/GL state), so a script
    calling this needs the ``if __name__ == "__main__":`` guard, as console scripts have.
    """
    log.info("experiments: %s", config)
    experiments = select(list(config.only))
    config.out.mkdir(parents=True, exist_ok=True)
    specs = plan(experiments, config.out, config.quick, config.overrides, config.figures, config.plants)
    from common import scenario as scenarios

    for s in specs:  # a bad --set is a usage error before anything runs
        scenarios.load(s.scenario, list(s.overrides))
    runs: dict[str, dict] = {s.name: {"status": "not run"} for s in specs}
    emit = on_event or (lambda kind, spec, rec: None)
    t0 = time.perf_counter()
    interrupted = False
    pool = ProcessPoolExecutor(
        max_workers=min(config.jobs, len(specs)) or 1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_ignore_sigint,
    )
    started: dict[str, float] = {}
    try:
        queued = list(specs)
        pending: dict[Future, RunSpec] = {}
        while queued or pending:
            # submit only as many as there are workers, so "started" means a worker has it
            while queued and len(pending) < config.jobs:
                s = queued.pop(0)
                started[s.name] = time.perf_counter()
                pending[pool.submit(run_one, s)] = s
                log.info("started %s", s.name)
                emit("started", s, {"suite_elapsed_s": started[s.name] - t0})
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                s = pending.pop(f)
                try:
                    rec = f.result()
                except Exception as exc:  # the worker died (BrokenProcessPool, ...)
                    rec = {
                        "status": "failed",
                        "metrics": {},
                        "derived": {},
                        "error": f"{type(exc).__name__}: {exc}",
                        "elapsed_s": time.perf_counter() - started[s.name],
                    }
                runs[s.name] = rec
                log.info("finished %s: %s in %.1f s", s.name, rec["status"], rec.get("elapsed_s", 0.0))
                emit("finished", s, rec | {"suite_elapsed_s": time.perf_counter() - t0})
        pool.shutdown(wait=True)
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: stopping the pool")
        _stop_pool(pool)
        for n, r in runs.items():
            if r.get("status") == "not run":
                r["status"] = "interrupted" if n in started else "not run"
    by_key = {(s.experiment, s.plant, s.on): runs[s.name] for s in specs}
    rows: list[Row] = []
    for plant in config.plants:
        for e in experiments:
            rows += rows_for(e, by_key[(e.id, plant, True)], by_key[(e.id, plant, False)], plant)
    res = SuiteResult(config, experiments, specs, runs, rows, interrupted, time.perf_counter() - t0)
    write_results(res)
    return res


# ============================================================================ output
def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    return v


def fmt(v: Any) -> str:
    """A table cell: 4 significant digits, yes/no, ∞ for never, — for missing."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        if math.isnan(v):
            return "nan"
        return f"{v:.4g}"
    if isinstance(v, str) and v.strip().lower() in ("inf", "+inf", "infinity"):
        return "∞ (never)"
    return str(v)


BETTER_TEXT = {"with": "yes (with)", "without": "no (without)", "equal": "no (equal)", "n/a": "n/a"}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[Row]) -> str:
    lines = [
        "| experiment | plant | method | measure | with | without | better? | target (with) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        tgt = ""
        if r.target:
            met = {True: " ✓", False: " ✗", None: ""}[r.target_met]
            tgt = f"{r.target}{met}"
        cells = (
            r.experiment,
            r.plant,
            r.method,
            r.measure,
            fmt(r.with_value),
            fmt(r.without_value),
            BETTER_TEXT[r.better],
            tgt,
        )
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines)


def _measured(rows: list[Row]) -> str:
    parts = []
    for r in rows:
        s = f"{r.measure}: {fmt(r.with_value)} with, {fmt(r.without_value)} without"
        s += {"with": " (better with)", "without": " (better without)", "equal": " (equal)", "n/a": ""}[r.better]
        if r.target and r.target_met is not None:
            s += f", target {r.target} {'met' if r.target_met else 'not met'}"
        parts.append(s)
    return "; ".join(parts) + "."


def verdict(rows: list[Row]) -> str:
    """One sentence: how many measures the method improves, and the targets."""
    n = {k: sum(1 for r in rows if r.better == k) for k in ("with", "without", "equal", "n/a")}
    parts = [f"with the method on, {n['with']} of {len(rows)} measures are better"]
    if n["equal"]:
        parts.append(f"{n['equal']} equal")
    if n["without"]:
        parts.append(
            f"{n['without']} better without (" + ", ".join(r.measure for r in rows if r.better == "without") + ")"
        )
    if n["n/a"]:
        parts.append(f"{n['n/a']} not comparable")
    tg = [r for r in rows if r.target_met is not None]
    if tg:
        missed = [r for r in tg if not r.target_met]
        parts.append(
            f"targets met {len(tg) - len(missed)}/{len(tg)}"
            + (" (missed: " + ", ".join(f"{r.measure} {r.target}" for r in missed) + ")" if missed else "")
        )
    s = "; ".join(parts) + "."
    return s[0].upper() + s[1:]


def render_markdown(res: SuiteResult) -> str:
    cfg = res.config
    out = ["# telerobot experiments — results", ""]
    out.append(
        "Paper: Yang et al., *Neural-Learning-Based Telerobot Control With Guaranteed Performance*, "
        "IEEE T-Cyb 2017, section V. Every run is in-process on simulated time (deterministic for a "
        "scenario and seed); *with* = the method's switch true, *without* = false, all else equal. "
        "*better?* says whether the run with the method has the better value (information, not a "
        "pass/fail); lower is better for errors, times, contacts and violations, higher for "
        "distances; ∞ = never restored."
    )
    out.append("")
    if cfg.quick:
        durs = ", ".join(
            f"{e.id} {e.quick_s:g} s" + (" = 1 s approach + 4 cycles" if e.id == "A" else "") for e in res.experiments
        )
        out.append(
            f"**Quick mode (`--quick`)**: durations shortened ({durs}) — a smoke test, not the "
            "paper's full runs; a `--set duration_s=…` below overrides these."
        )
        out.append("")
    if cfg.overrides:
        out.append("Overrides on every run: " + ", ".join(f"`{o}`" for o in cfg.overrides))
        out.append("")
    if res.interrupted:
        out.append("**Interrupted (Ctrl-C)**: only the runs that finished are in the table.")
        out.append("")
    out.append(f"Wall time {res.wall_s:.1f} s, {cfg.jobs} parallel job(s).")
    if "sea" in cfg.plants:
        out += [
            "",
            "Plants: *rigid* = torque straight on the links; *sea* = Baxter's series-elastic joints "
            '(`sim.actuators = "sea"`: a motor drives each link through a spring under a torque loop; '
            "docs/decisions.md, Simulation).",
        ]
    out += ["", "## Results", "", markdown_table(res.rows), ""]
    failed = [(n, r) for n, r in res.runs.items() if r.get("status") == "failed"]
    if failed:
        out += ["## Failed runs", ""]
        out += [f"- `{n}`: {r.get('error')}" for n, r in failed]
        out.append("")
    out += ["## Experiments", ""]
    specs = {(s.experiment, s.plant, s.on): s for s in res.specs}
    for e in res.experiments:
        out += [f"### {e.id}: {e.title}", ""]
        out.append(
            f"Scenario `{e.scenario}`, toggling `{e.switch}`"
            + (f", with {', '.join(f'`{o}`' for o in e.overrides)}" if e.overrides else "")
            + "."
        )
        out += ["", f"**Paper:** {e.claim}", ""]
        for plant in cfg.plants:
            on, off = specs[(e.id, plant, True)], specs[(e.id, plant, False)]
            erows = [r for r in res.rows if r.experiment == e.id and r.plant == plant]
            where = f" ({plant} plant)" if len(cfg.plants) > 1 or plant != "rigid" else ""
            out += [f"**Measured{where}:** {_measured(erows)} {verdict(erows)}", ""]
            note = e.sea_note if plant == "sea" else e.note
            if note:
                out += [f"**Why{where}:** {note}", ""]
            for fig in e.figures:
                cells = []
                for s, label in ((on, "with"), (off, "without")):
                    if (Path(s.out_dir) / fig).exists():
                        cells.append(f"![{e.id} {label}: {fig}]({s.name}/{fig})")
                if cells:
                    out.append(f"{fig}{where} — with (left) / without (right):")
                    out += ["", " ".join(cells), ""]
    out += [
        "## Runs",
        "",
        "slave tick: median wall time of the slave node's step in the run (kinematic and dynamic "
        "level, one MuJoCo step, the messages it builds) [µs]; realtime factor: simulated / wall "
        "time of the whole in-process run (master, perception, recorder included).",
        "",
        "| run | plant | status | sim [s] | elapsed [s] | realtime factor | slave tick [µs] | overrides |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in res.specs:
        r = res.runs[s.name]
        m = r.get("metrics", {})
        out.append(
            f"| [{s.name}]({s.name}/) | {s.plant} | {r.get('status')} | {fmt(m.get('duration_s'))} | "
            f"{fmt(r.get('elapsed_s'))} | {fmt(m.get('realtime_factor'))} | "
            f"{fmt(r.get('derived', {}).get('slave_tick_us'))} | "
            f"{' '.join(f'`{o}`' for o in s.overrides)} |"
        )
    out.append("")
    return "\n".join(out)


def results_json(res: SuiteResult) -> dict:
    cfg = res.config
    runs = []
    for s in res.specs:
        r = res.runs[s.name]
        runs.append(
            {
                "name": s.name,
                "experiment": s.experiment,
                "plant": s.plant,
                "method_on": s.on,
                "scenario": s.scenario,
                "overrides": list(s.overrides),
                "dir": s.name,
                "status": r.get("status"),
                "error": r.get("error"),
                "elapsed_s": r.get("elapsed_s"),
                "metrics": r.get("metrics", {}),
                "derived": r.get("derived", {}),
            }
        )
    return _clean(
        {
            "paper": "Yang et al., IEEE T-Cyb 2017, section V",
            "quick": cfg.quick,
            "only": list(cfg.only),
            "jobs": cfg.jobs,
            "overrides": list(cfg.overrides),
            "plants": list(cfg.plants),
            "interrupted": res.interrupted,
            "wall_s": res.wall_s,
            "experiments": [
                {
                    "id": e.id,
                    "title": e.title,
                    "scenario": e.scenario,
                    "switch": e.switch,
                    "method": e.method,
                    "claim": e.claim,
                    "note": e.note,
                    "duration_s": e.quick_s if cfg.quick else None,
                }
                for e in res.experiments
            ],
            "rows": [asdict(r) for r in res.rows],
            "runs": runs,
        }
    )


def write_results(res: SuiteResult) -> tuple[Path, Path]:
    md, js = res.config.out / "results.md", res.config.out / "results.json"
    md.write_text(render_markdown(res))
    js.write_text(json.dumps(results_json(res), indent=2, sort_keys=False))
    return md, js
