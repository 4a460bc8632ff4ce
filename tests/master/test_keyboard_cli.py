"""`telerobot master --input keyboard` driven through a pseudo-terminal, observed over Zenoh.

The test process is the Zenoh peer the master connects to (loopback, explicit endpoints,
multicast scouting off, a robot name unique to the test) and plays the slave: it
publishes slave/state and subscribes to master/command. Waits are on conditions.
"""

from __future__ import annotations

import fcntl
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time

import numpy as np
import pytest

from common.messages import SlaveState
from common.netconfig import NetConfig
from common.waiting import free_port
from common.zenoh_bus import ZenohBus
from master.mapping import WorkspaceMapping

PY = sys.executable
X_E = np.array([0.6, -0.4, 0.2])  # [m] where the fake slave says the end effector is
STEP_MM = 4.0
SETTLE_TOL = 2e-5  # [m] the jog filter settles to 1e-6 of a step in ~1.5 s


class Master:
    """The master CLI in a pty, plus a Zenoh peer that sees its commands."""

    def __init__(self, robot: str) -> None:
        self.port = free_port()
        self.robot = robot
        self.bus = ZenohBus.open(
            NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{self.port}",), connect=(), robot=robot)
        )
        self.cmd = self.bus.subscribe("master/command", mode="latest")
        self.state_pub = self.bus.publisher("slave/state")
        self._stop = threading.Event()
        self._slave = threading.Thread(target=self._publish_state, daemon=True)
        self._slave.start()
        argv = [
            PY,
            "-m",
            "telerobot",
            "master",
            "--input",
            "keyboard",
            "--step-mm",
            str(STEP_MM),
            "--mode",
            "peer",
            "--listen",
            "tcp/127.0.0.1:0",
            "--connect",
            f"tcp/127.0.0.1:{self.port}",
            "--robot",
            robot,
        ]
        self.pid, self.fd = pty.fork()
        if self.pid == 0:  # child: become the master CLI on the pty
            os.execv(PY, argv)
        # a wide terminal, so the whole status line is drawn (it is cut at the width)
        fcntl.ioctl(self.fd, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 250, 0, 0))
        self.output = b""
        self.last = None

    def _publish_state(self) -> None:
        while not self._stop.wait(0.02):  # 50 Hz is plenty for the status line
            self.state_pub.publish(SlaveState(t=time.time(), x_e=X_E, x_d=X_E + [0.003, 0, 0.004], d=0.42, alpha=0.25))

    def read(self) -> None:
        while True:
            r, _, _ = select.select([self.fd], [], [], 0)
            if not r:
                return
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # EIO: the child closed the pty
                return
            if not data:
                return
            self.output += data

    def wait(self, pred, what: str, timeout_s: float = 20.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.read()
            for msg in self.cmd.take():
                self.last = msg
            if pred():
                return
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for {what}; output so far:\n{self.output.decode(errors='replace')}")

    def settled_at(self, target) -> bool:
        return (
            self.last is not None
            and float(np.max(np.abs(self.last.x_d - target))) < SETTLE_TOL
            and float(np.linalg.norm(self.last.xdot_d)) < 1e-4
        )

    def key(self, k: str) -> None:
        os.write(self.fd, k.encode())

    def wait_exit(self, timeout_s: float = 15.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.read()
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.pid = 0
                return os.waitstatus_to_exitcode(status)
            time.sleep(0.02)
        raise AssertionError(f"master did not exit; output:\n{self.output.decode(errors='replace')}")

    def close(self) -> None:
        self._stop.set()
        self._slave.join(timeout=2)
        if self.pid:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        os.close(self.fd)
        self.bus.close()


def processes_with(token: str) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    if token.encode() in f.read():
                        out.append(int(d))
            except OSError:
                pass
    return out


@pytest.fixture
def master():
    robot = f"kbtest{os.getpid()}x{free_port()}"
    m = Master(robot)
    yield m
    m.close()


@pytest.mark.slow
def test_keys_move_x_d_by_the_mapped_step_and_quit_cleanly(master):
    A = WorkspaceMapping().linear  # R_z(beta) S_m [m/mm]
    master.wait(lambda: master.settled_at(X_E), "the first commands at the slave's end effector")
    master.wait(lambda: b"|e|=" in master.output and b"link ok" in master.output, "a status line fed by slave/state")
    assert b"d=0.420m" in master.output and b"a=0.25" in master.output and b"|e|=  5.0mm" in master.output
    target = X_E.copy()
    for key, step in (
        ("w", [0, STEP_MM, 0]),
        ("d", [STEP_MM, 0, 0]),
        ("r", [0, 0, STEP_MM]),
        ("\x1b[D", [-STEP_MM, 0, 0]),
        ("s", [0, -STEP_MM, 0]),
    ):
        master.key(key)
        target = target + A @ np.asarray(step, dtype=float)
        master.wait(lambda: master.settled_at(target), f"x_d to settle after key {key!r}")
        assert master.last.enabled and master.last.source == "keyboard" and not master.last.clamped
    np.testing.assert_allclose(WorkspaceMapping().to_robot(master.last.x_m), master.last.x_d, atol=1e-9)
    master.key(" ")  # disable: the next moves are ignored and the command says so
    master.wait(lambda: master.last is not None and not master.last.enabled, "enabled=False")
    master.key("w")
    time.sleep(0.3)
    master.wait(lambda: master.settled_at(target), "x_d held while disabled")
    master.key("q")
    assert master.wait_exit() == 0
    attrs = termios.tcgetattr(master.fd)  # the pty's settings as the child left them
    assert attrs[3] & termios.ICANON and attrs[3] & termios.ECHO, "terminal mode not restored"
    assert processes_with(master.robot) == [], "a master process was left behind"


def test_ctrl_c_exits_cleanly(master):
    master.wait(lambda: master.last is not None, "first command")
    master.key("\x03")  # the pty turns it into SIGINT (ISIG stays on in cbreak mode)
    assert master.wait_exit() == 0
    attrs = termios.tcgetattr(master.fd)
    assert attrs[3] & termios.ICANON and attrs[3] & termios.ECHO
    assert b"stopped (SIGINT)" in master.output
    assert processes_with(master.robot) == []


def test_keyboard_without_a_terminal_exits_2():
    p = subprocess.run(
        [PY, "-m", "telerobot", "master", "--input", "keyboard"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert "needs an interactive terminal" in p.stderr and "not a TTY" in p.stderr


def test_help_documents_the_keys():
    p = subprocess.run([PY, "-m", "telerobot", "master", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    for text in ("a/d", "s/w", "f/r", "space", "quit", "--input", "--match", "--connect"):
        assert text in p.stdout


@pytest.mark.slow
def test_scripted_line_over_zenoh_runs_to_its_end_and_exits():
    port, robot = free_port(), f"linetest{os.getpid()}x{free_port()}"
    with ZenohBus.open(NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{port}",), connect=(), robot=robot)) as bus:
        sub = bus.subscribe("master/command", mode="fifo")
        p = subprocess.Popen(
            [
                PY,
                "-m",
                "telerobot",
                "master",
                "--input",
                "line",
                "--move-s",
                "0.5",
                "--start",
                "home",
                "--rate-hz",
                "100",
                "--mode",
                "peer",
                "--listen",
                "tcp/127.0.0.1:0",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--robot",
                robot,
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
        assert p.returncode == 0, err
        assert "stopped (done)" in err
        msgs = sub.take()
        assert msgs, "no master/command arrived"
        np.testing.assert_allclose(msgs[-1].x_d, (0.6, -0.6, 0.2), atol=1e-9)  # ended at P2
        assert {m.source for m in msgs} <= {"line", "line/approach"}
