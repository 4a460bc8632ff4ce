"""The slave's own envelope and what the operator is told, with real processes over real
Zenoh on loopback: `telerobot slave` and `telerobot master` as subprocesses, a second
Zenoh session in the test publishing what an attacker would.

* A 100 m target and ẋ_d = 999 m/s from a second session: x_d stays inside the slave's
  box, its speed measured from slave/state never above the limit, clamps reported.
* A slave restarted under a running master: no x_d step above the jump limit.
* slave/state's mode and the master's status line for an idle (hold-mode) slave and a
  holding one.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from common.messages import MasterCommand
from common.netconfig import NetConfig
from common.recorder import Recorder
from common.recording import read_recording
from common.waiting import free_port, stop_process, wait_until
from common.zenoh_bus import open_bus
from master.workspace import NATURAL_EE
from slave.config import ControllerConfig

PY = sys.executable
ENV = ControllerConfig().envelope
BOX_LO, BOX_HI = (np.asarray(b) for b in ENV.box())
VMAX = ENV.speed_max_m_s  # [m/s]
JUMP_M = ControllerConfig().target_jump_m  # [m]
TWO_LEVEL = ["slave", "--scenario", "idle", "--set", "controller.mode=full"]  # the paper's controller, no perception
TOL = 1e-9  # [m] rounding


def stop(p: subprocess.Popen) -> str:
    """SIGTERM, exit 0, and the process's log."""
    rc = stop_process(p, log_path=p.logname)  # type: ignore[attr-defined]
    text = open(p.logname, errors="replace").read()  # type: ignore[attr-defined]
    assert rc == 0, text[-3000:]
    return text


def peer(port: int) -> list[str]:
    return ["--listen", "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}"]


class Session:
    """The test's own Zenoh session: listens on ``port`` (the processes connect to it),
    records everything, reads slave/state and may publish master/command itself."""

    def __init__(self, port: int, path) -> None:
        self.bus = open_bus(NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{port}",)))
        self.path = str(path)
        self.rec = Recorder(self.bus, self.path, {"scenario": "slave envelope test"})
        self.state = self.bus.subscribe("slave/state", mode="latest")

    def latest_state(self):
        self.state.take()
        return self.state.last

    def close(self):
        self.rec.close()
        self.bus.close()
        return read_recording(self.path)


def states(rec) -> dict[str, np.ndarray]:
    st = rec.series("slave/state")
    order = np.argsort(st["t"], kind="stable")
    return {k: v[order] for k, v in st.items()}


@pytest.mark.slow
def test_runaway_targets_from_a_second_session_stay_inside_the_envelope(procs, tmp_path):
    port = free_port()
    sess = Session(port, tmp_path / "rec.mcap")
    slave = procs.telerobot("slave", [*TWO_LEVEL, "--metrics", str(tmp_path / "slave.json"), *peer(port)])
    try:
        wait_until(lambda: sess.latest_state() is not None, 60, "slave/state", [slave])
        attacker = sess.bus.publisher("master/command")
        here = np.asarray(sess.latest_state().x_e, float)

        sent = [0]

        def send(x_d, xdot_d, seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:  # 100 Hz, as a master would
                sent[0] = attacker.publish(MasterCommand(x_d=np.asarray(x_d, float), xdot_d=np.asarray(xdot_d, float)))
                time.sleep(0.01)

        send(here, (0, 0, 0), 0.5)  # a well-behaved start
        send((100.0, -100.0, 100.0), (0, 0, 0), 2.0)  # 100 m away (passes the ±1000 m schema)
        x_now = np.asarray(sess.latest_state().x_d, float)
        send(x_now, (999.0, 0, 0), 2.0)  # 999 m/s from a point that does not move
        send(x_now, (0, 999.0, -999.0), 1.0)
        wait_until(lambda: sess.latest_state().cmd_seq >= sent[0], 30, "the last command at the slave", [slave])
        log = stop(slave)
    finally:
        rec = sess.close()
    st = states(rec)
    x_d, t = st["x_d"], st["t"]
    assert len(t) > 500, "too few slave/state to judge"  # a loaded host skips ticks (sim time lags)
    assert (x_d >= BOX_LO - TOL).all() and (x_d <= BOX_HI + TOL).all()
    speed = np.linalg.norm(np.diff(x_d, axis=0), axis=1) / np.diff(t)
    print(
        f"x_d speed from slave/state: max {speed.max():.4f} m/s (limit {VMAX} m/s); x_d range {x_d.min(0)} .. {x_d.max(0)}"
    )
    assert speed.max() <= VMAX * (1 + 1e-9)
    # the 100 m target was approached (at the resume speed) and not reached; the 999 m/s
    # commands did not carry x_d away from where they said it was
    assert np.linalg.norm(x_d[-1] - x_now) <= VMAX * 0.01 + VMAX**2 / (2 * ENV.accel_max_m_s2) + 0.01
    events = [m for _, _, m in rec.messages("slave/event") if m.kind == "clamp"]
    assert events and "position" in events[0].detail + " ".join(e.detail for e in events)
    assert any("speed" in e.detail for e in events)
    # at most one report per report_s, plus the final one at stop
    span = (events[-1].stamp_ns - events[0].stamp_ns) / 1e9
    assert len(events) <= span / ENV.report_s + 2
    clamps = json.loads((tmp_path / "slave.json").read_text())["node_metrics"]["clamps"]
    assert clamps["position"] > 100 and clamps["speed"] > 100, clamps
    assert "Traceback" not in log


@pytest.mark.slow
def test_a_slave_restarted_under_a_running_master_approaches_its_target(procs, tmp_path):
    """The master holds a point 133 mm from the natural posture's end effector (where the
    first slave went); that slave is killed and a new one started at the natural
    posture: its x_d starts at its own end effector and goes to the master's target
    without a step above target_jump_m (it stepped the 133 mm before). A static target:
    a slave on a loaded host runs slower than real time, and a moving operator would
    outrun it in its sim time."""
    port = free_port()
    sess = Session(port, tmp_path / "rec.mcap")
    s1 = procs.telerobot("slave", [*TWO_LEVEL, *peer(port)])
    try:
        wait_until(lambda: sess.latest_state() is not None, 60, "slave/state", [s1])
        target = np.asarray(NATURAL_EE) + [0.0, -0.133, 0.0]
        point = ",".join(f"{v:.4f}" for v in target)
        master = procs.telerobot(
            "master", ["master", "--input", "hold", "--point", point, "--keep-running", *peer(port)]
        )
        wait_until(
            lambda: np.linalg.norm(sess.latest_state().x_d - target) < 1e-3, 120, "the first slave at the target", [s1]
        )
        s1.kill()
        s1.wait(timeout=10)
        first_t = [None]
        s2 = procs.telerobot("slave", [*TWO_LEVEL, *peer(port)])

        def new_slave_following() -> bool:
            st = sess.latest_state()
            if st.t < 0.5 and first_t[0] is None:
                first_t[0] = st.t  # a state of the new slave (its sim time restarted)
            at = np.linalg.norm(np.asarray(st.x_d) - target) < 1e-6
            return first_t[0] is not None and st.t > 0.5 and st.mode == "follow" and at

        wait_until(new_slave_following, 90, "the restarted slave following", [s2, master])
        stop(master)
        stop(s2)
    finally:
        rec = sess.close()
    # the new slave's states: after its sim time restarted near 0
    st = [(m.t, m.x_d, m.x_e, m.mode) for _, _, m in rec.messages("slave/state")]
    restart = max(i for i in range(1, len(st)) if st[i][0] < st[i - 1][0])  # its sim time starts again at 0
    new = st[restart:]
    t = np.array([s[0] for s in new])
    x_d = np.array([s[1] for s in new])
    steps = np.linalg.norm(np.diff(x_d, axis=0), axis=1)
    print(
        f"restarted slave: first x_d {np.linalg.norm(x_d[0] - new[0][2]) * 1e3:.1f} mm from its x_e, largest x_d step {steps.max() * 1e3:.3f} mm"
    )
    assert np.linalg.norm(x_d[0] - new[0][2]) < 0.01  # starts at its own end effector
    assert steps.max() <= JUMP_M
    assert (steps / np.diff(t)).max() <= VMAX * (1 + 1e-9)
    modes = [s[3] for s in new]
    assert modes[0] == "hold" or modes[0] == "resume"
    following = [i for i, m in enumerate(modes) if m == "follow"]  # (then hold: the master stops first)
    assert "resume" in modes[: following[0]]
    np.testing.assert_allclose(x_d[following[-1]], target, atol=1e-6)


STATUS = re.compile(r"telerobot master: slave status: (.*)")


@pytest.mark.slow
def test_the_operator_is_told_when_the_slave_does_not_follow(procs, tmp_path):
    """An idle slave (its scenario holds a posture): slave/state says mode idle and the
    master's status line says so, not "link ok". A slave waiting for perception holds:
    mode hold, and the master's line says holding."""
    port = free_port()
    sess = Session(port, tmp_path / "rec.mcap")
    idle = procs.telerobot("slave", ["slave", "--scenario", "idle", *peer(port)])
    try:
        wait_until(lambda: sess.latest_state() is not None, 60, "slave/state", [idle])
        master = procs.telerobot("master", ["master", "--input", "hold", "--keep-running", *peer(port)])
        wait_until(lambda: sess.latest_state().cmd_seq > 50, 60, "commands at the slave", [idle, master])
        assert sess.latest_state().mode == "idle"
        text = stop(master)
        stop(idle)
        lines = STATUS.findall(text)
        print("\n".join(lines))
        assert any("slave in hold mode" in ln and "not following" in ln for ln in lines), text[-2000:]
        assert not any("link ok" in ln for ln in lines)
        assert all("no obstacle" in ln for ln in lines if "|e|" in ln) and not any("d=10.000m" in ln for ln in lines)

        # the paper's controller waiting for perception that never comes: the watchdog holds
        holding = procs.telerobot("slave", [*TWO_LEVEL, "--set", "perception.source=kinect", *peer(port)])
        wait_until(lambda: sess.latest_state().mode == "hold" and sess.latest_state().t > 0.5, 60, "hold", [holding])
        master = procs.telerobot("master", ["master", "--input", "hold", "--keep-running", *peer(port)])
        wait_until(lambda: sess.latest_state().cmd_seq > 50, 60, "commands at the slave", [holding, master])
        assert sess.latest_state().mode == "hold" and sess.latest_state().stale_perception
        text = stop(master)
        stop(holding)
    finally:
        rec = sess.close()
    lines = STATUS.findall(text)
    print("\n".join(lines))
    assert any("holding (no perception)" in ln for ln in lines), text[-2000:]
    assert not any("link ok" in ln for ln in lines)
    modes = {m.mode for _, _, m in rec.messages("slave/state")}
    assert {"idle", "hold"} <= modes
