"""What the user types wins over the scenario, for every process command; and a node's
--metrics FILE survives a kill -9 (real processes, real Zenoh on loopback)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from common.waiting import free_port, wait_until

PY = sys.executable
pytestmark = pytest.mark.slow  # real processes, each starting its node


def _scenario(tmp_path, robot: str) -> str:
    path = tmp_path / "robot.toml"
    path.write_text(
        f'name = "robot"\nrobot = "{robot}"\nduration_s = 3.0\n'
        '[master]\ninput = "waypoints"\n[controller]\nmode = "hold"\n[perception]\nsource = "none"\n'
    )
    return str(path)


def _first_lines(args: list[str], token: str, timeout: float = 120) -> str:
    """Start ``telerobot ARGS``, read stderr until a line holds ``token``, stop it; the text read."""
    p = subprocess.Popen([PY, "-m", "telerobot", *args], stderr=subprocess.PIPE, text=True)
    seen = []
    try:
        wait_until(lambda: seen.append(p.stderr.readline()) or token in seen[-1] or p.poll() is not None, timeout)
    finally:
        p.send_signal(signal.SIGINT)  # often before the node's own handlers are installed
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            raise AssertionError(f"telerobot {args[0]} did not stop on Ctrl-C: {''.join(seen)}") from None
    return "".join(seen)


def _net() -> list[str]:
    return ["--listen", f"tcp/127.0.0.1:{free_port()}"]


def test_master_input_flags_beat_the_scenario():
    out = _first_lines(
        ["master", "--scenario", "collision_avoidance", "--input", "hold", "--rate-hz", "50", *_net()],
        "input at",
    )
    assert "hold input at 50 Hz" in out, out  # the scenario says waypoints at 100 Hz
    plain = _first_lines(["master", "--scenario", "collision_avoidance", *_net()], "input at")
    assert "waypoints input at 100 Hz" in plain, plain  # nothing typed: the scenario's


@pytest.mark.parametrize("command", ["slave", "perception", "record"])
def test_a_typed_robot_beats_the_scenario_robot(tmp_path, command):
    sc = _scenario(tmp_path, "from_scenario")
    token = "recording telerobot/" if command == "record" else "Ctrl-C to stop"
    extra = ["--out", str(tmp_path / "r.mcap")] if command == "record" else []
    typed = _first_lines([command, "--scenario", sc, "--robot", "typed", *extra, *_net()], token)
    assert ("telerobot/typed/" if command == "record" else "robot=typed") in typed, typed
    untyped = _first_lines([command, "--scenario", sc, *extra, *_net()], token)
    assert ("telerobot/from_scenario/" if command == "record" else "robot=from_scenario") in untyped, untyped


def test_node_metrics_file_survives_sigkill(tmp_path):
    path = tmp_path / "slave.json"
    p = subprocess.Popen(
        [PY, "-m", "telerobot", "slave", "--metrics", str(path), "--metrics-every-s", "0.5", *_net()],
        stderr=subprocess.DEVNULL,
    )
    try:

        def ticked() -> bool:
            try:
                return json.loads(path.read_text())["ticks"] > 500  # a write is atomic: never half a file
            except FileNotFoundError:
                return False

        wait_until(ticked, 120, "a metrics snapshot with ticks", procs=[p])
    finally:
        p.kill()  # SIGKILL: no exit handler runs
        p.wait()
    m = json.loads(path.read_text())
    assert m["partial"] is True and m["scenario"] == "idle" and m["achieved_hz"] > 0
    assert not list(tmp_path.glob(".*.tmp")), "a temporary file left next to the metrics"
