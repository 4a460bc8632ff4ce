"""`telerobot view` as a real process: under Xvfb against a live Zenoh publisher.

The publisher is an in-test ZenohBus on an explicit loopback port (multicast off) with a
robot name of its own, publishing WorldState, SlaveState, MasterCommand and
CollisionInfo at 50 Hz from a pose the test changes. Screenshots are grabbed from the
virtual display (Pillow's XCB grab) and compared with an offscreen render of the same
scene from the same camera: the arm must be drawn where that render puts it, and the
picture must change when the joint angles change. Every wait is on a condition.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common.messages import ArmCollision, CollisionInfo, MasterCommand, Obstacle, SlaveState, WorldState
from common.netconfig import NetConfig
from common.robot_model import LEFT_NATURAL_POSTURE, NATURAL_POSTURE
from common.waiting import free_port, wait_until

PY = sys.executable
Q_A = np.array(NATURAL_POSTURE)
Q_B = Q_A + np.array([1.2, 1.3, 0.0, -1.44, 0.0, 0.0, 0.0])  # swing out and stretch: a different silhouette
X_D = np.array([0.75, -0.55, 0.1])
BALL = Obstacle(name="ball", shape="sphere", size=np.array([0.08, 0.0, 0.0]), pos=np.array([0.85, -0.05, 0.25]))
P_CR = np.array([0.7, -0.25, 0.2])


def red_mask(img: np.ndarray) -> np.ndarray:
    """Baxter-red pixels (the robot): R well above G and B (floor/sky are grey, the ball yellow)."""
    f = img[..., :3].astype(float)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    return (r > 40) & (r > 1.8 * g) & (r > 1.8 * b)


def green_mask(img: np.ndarray) -> np.ndarray:
    f = img[..., :3].astype(float)
    return (f[..., 1] > 80) & (f[..., 1] > 1.6 * f[..., 0]) & (f[..., 1] > 1.6 * f[..., 2])


def yellow_mask(img: np.ndarray) -> np.ndarray:
    f = img[..., :3].astype(float)
    return (
        (f[..., 0] > 80)
        & (f[..., 1] > 0.45 * f[..., 0])
        & (f[..., 1] < 0.95 * f[..., 0])
        & (f[..., 2] < 0.45 * f[..., 0])
    )


# ============================================================================ fixtures
class Publisher:
    """World/slave/master/perception messages at 50 Hz from ``self.q`` (thread)."""

    def __init__(self, port: int, robot: str) -> None:
        from common.zenoh_bus import ZenohBus

        self.port, self.robot = port, robot
        self.bus = ZenohBus.open(NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{port}",), connect=(), robot=robot))
        self.pubs = {
            t: self.bus.publisher(t) for t in ("world/state", "slave/state", "master/command", "perception/collision")
        }
        self.q = Q_A.copy()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        t = 0.0
        while not self.stop.is_set():
            q = self.q.copy()
            self.pubs["world/state"].publish(
                WorldState(t=t, q_right=q, q_left=LEFT_NATURAL_POSTURE.copy(), obstacles=(BALL,))
            )
            self.pubs["slave/state"].publish(SlaveState(t=t, q=q, x_e=X_D + 0.01, x_d=X_D, d=0.3, alpha=0.2))
            self.pubs["master/command"].publish(MasterCommand(x_d=X_D))
            self.pubs["perception/collision"].publish(
                CollisionInfo(
                    arms={
                        "right": ArmCollision(p_cr=P_CR, p_co=BALL.pos, d=0.3, obstacle=True),
                        "left": ArmCollision(),
                    }
                )
            )
            t += 0.02
            self.stop.wait(0.02)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.bus.close()


@pytest.fixture
def publisher():
    pub = Publisher(free_port(), f"viewtest{os.getpid()}")
    yield pub
    pub.close()


def view_cmd(pub: Publisher, *extra: str) -> list[str]:
    return [
        PY,
        "-m",
        "telerobot",
        "view",
        "--mode",
        "peer",
        "--listen",
        "tcp/127.0.0.1:0",
        "--connect",
        f"tcp/127.0.0.1:{pub.port}",
        "--robot",
        pub.robot,
        *extra,
    ]


def start(cmd: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop_proc(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(10)


def grab(display: str) -> np.ndarray:
    from PIL import ImageGrab

    return np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))


def window_box(img: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of the non-white part of the screen: the viewer's window."""
    dark = np.any(img < 250, axis=2)
    if dark.sum() < 1000:
        return None
    ys, xs = np.nonzero(dark)
    return xs.min(), ys.min(), xs.max() + 1, ys.max() + 1


def predicted_image(q: np.ndarray, width: int, height: int) -> np.ndarray:
    """Offscreen render of the published scene (robot, ball, x_d, collision pair), same camera as the window."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from telerobot.viz.render import FrameRenderer
    from telerobot.viz.scene_pose import SceneState

    st = SceneState()
    st.set("world/state", WorldState(q_right=q, q_left=LEFT_NATURAL_POSTURE.copy(), obstacles=(BALL,)))
    st.set("slave/state", SlaveState(q=q, x_d=X_D, x_e=X_D))
    st.set("master/command", MasterCommand(x_d=X_D))
    st.set("perception/collision", CollisionInfo(arms={"right": ArmCollision(p_cr=P_CR, p_co=BALL.pos, obstacle=True)}))
    with FrameRenderer(width, height, camera="oblique") as fr:
        return fr.render(st)


def predicted_red(q: np.ndarray, width: int, height: int) -> np.ndarray:
    """Red mask of an offscreen render of the published scene, same camera as the window."""
    return red_mask(predicted_image(q, width, height))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / max(1, float((a | b).sum()))


def env_with(**kw) -> dict:
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    env.update(kw)
    return env


# ============================================================================ tests
@pytest.mark.slow
def test_view_draws_the_arm_where_it_is_and_follows_the_joints(xvfb, publisher, tmp_path):
    proc = start(view_cmd(publisher), env_with(DISPLAY=xvfb))
    predictions: dict[tuple, np.ndarray] = {}
    last: dict = {}

    def shows(q: np.ndarray):
        """(box, window image) once the window's red pixels match the render of pose q."""
        if proc.poll() is not None:
            raise AssertionError(f"view exited {proc.returncode}: {proc.stderr.read()[-2000:]}")
        img = grab(xvfb)
        box = window_box(img)
        if box is None:
            return None
        win = img[box[1] : box[3], box[0] : box[2]]
        w, h = win.shape[1], win.shape[0]
        if w < 200 or h < 150:
            return None
        for qq in (Q_A, Q_B):
            if (qq.tobytes(), w, h) not in predictions:
                predictions[(qq.tobytes(), w, h)] = predicted_red(qq, w, h)
        mine = predictions[(q.tobytes(), w, h)]
        other = predictions[((Q_B if q is Q_A else Q_A).tobytes(), w, h)]
        red = red_mask(win)
        # the arm's own pixels: where the two poses' renders differ
        only_mine, only_other = mine & ~other, other & ~mine
        last.update(iou=iou(red, mine), hit=red[only_mine].mean(), stray=red[only_other].mean(), box=box, img=img)
        ok = last["iou"] > 0.6 and last["hit"] > 0.7 and last["stray"] < 0.3
        return (box, win) if ok else None

    def wait_shows(q: np.ndarray, what: str):
        try:
            return wait_until(lambda: shows(q), 30, what, interval_s=0.1)
        except TimeoutError:
            if "img" in last:
                from PIL import Image

                Image.fromarray(last["img"]).save(tmp_path / "last_screen.png")
            raise AssertionError(
                f"{what}: last red-pixel IoU with the offscreen render {last.get('iou')}, "
                f"arm pixels drawn {last.get('hit')}, the other pose's {last.get('stray')}, "
                f"window {last.get('box')}, screen saved to {tmp_path / 'last_screen.png'}"
            )

    try:
        # where: the window's red pixels match an offscreen render of the same scene and camera
        box, win_a = wait_shows(Q_A, "the arm drawn where the offscreen render puts it")
        assert last["hit"] > 0.7 and last["stray"] < 0.3
        assert shows(Q_B) is None, f"negative control: pose B must not match pose A's window ({last})"
        assert green_mask(win_a).sum() > 20, "x_d is not drawn"
        assert yellow_mask(win_a).sum() > 50, "the obstacle is not drawn"
        f = win_a.astype(float)  # the collision points and their line (magenta)
        assert ((f[..., 0] > 120) & (f[..., 2] > 120) & (f[..., 1] < 0.6 * f[..., 0])).sum() > 10, "no p_cr-p_co line"
        w, h = box[2] - box[0], box[3] - box[1]
        assert (predictions[(Q_A.tobytes(), w, h)] ^ predictions[(Q_B.tobytes(), w, h)]).sum() > 2000, (
            "test poses too similar"
        )

        publisher.q = Q_B.copy()
        _, win_b = wait_shows(Q_B, "the window to show the new joint angles")
        assert np.abs(win_b.astype(int) - win_a.astype(int)).sum(axis=2).astype(bool).sum() > 2000

        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(10)
        assert rc == 0, proc.stderr.read()[-2000:]
        assert time.monotonic() - t0 < 10
        err = proc.stderr.read()
        assert "fps" in err and "Traceback" not in err
    finally:
        stop_proc(proc)


OVERLAY_PX = (300, 260)  # [px] width, height of the window's text overlay, top left (left out)


def scene_mismatch(win: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Share of pixels unlike the offscreen render of the same size, in each cell of a 4x4
    grid over the window; the text overlay (top left) is left out (a cell all overlay: NaN)."""
    h, w = win.shape[:2]
    differ = np.abs(win.astype(int) - predicted_image(q, w, h).astype(int)).sum(axis=2) > 90
    keep = np.ones((h, w), bool)
    keep[: OVERLAY_PX[1], : OVERLAY_PX[0]] = False
    cells = np.full((4, 4), np.nan)
    for i in range(4):
        for j in range(4):
            sl = (slice(i * h // 4, (i + 1) * h // 4), slice(j * w // 4, (j + 1) * w // 4))
            if keep[sl].any():
                cells[i, j] = differ[sl][keep[sl]].mean()
    return cells


@pytest.mark.slow
def test_view_scene_covers_the_whole_window_at_any_size(xvfb, publisher, tmp_path):
    """The scene fills the window: every cell of it matches an offscreen render of that
    size (the passive viewer drew into two thirds of the screen, the rest black), also
    after the window is resized to another aspect ratio."""
    proc = start(view_cmd(publisher, "--window", "640x480"), env_with(DISPLAY=xvfb))
    last: dict = {}

    def fills(size: tuple[int, int]):
        if proc.poll() is not None:
            raise AssertionError(f"view exited {proc.returncode}: {proc.stderr.read()[-2000:]}")
        img = grab(xvfb)
        box = window_box(img)
        if box is None or (box[2] - box[0], box[3] - box[1]) != size:
            last.update(box=box)
            return None
        cells = scene_mismatch(img[box[1] : box[3], box[0] : box[2]], Q_A)
        last.update(box=box, cells=cells, img=img)
        return cells if np.nanmax(cells) < 0.1 else None

    def wait_fills(size, what):
        try:
            wait_until(lambda: fills(size) is not None, 60, what, interval_s=0.2)
            return last["cells"]
        except TimeoutError:
            if "img" in last:
                from PIL import Image

                Image.fromarray(last["img"]).save(tmp_path / "last_screen.png")
            raise AssertionError(f"{what}: window {last.get('box')}, mismatch per cell {last.get('cells')}") from None

    try:
        cells = wait_fills((640, 480), "the scene filling the 640x480 window")
        assert np.nanmax(cells) < 0.1
        # negative control: the other pose differs clearly in some cell
        box = last["box"]
        assert np.nanmax(scene_mismatch(last["img"][box[1] : box[3], box[0] : box[2]], Q_B)) > 0.1
        xdotool = shutil.which("xdotool")
        if xdotool is None:
            pytest.skip("xdotool is not installed (./install.sh installs it): cannot resize the window")
        wid = wait_until(
            lambda: subprocess.run(
                [xdotool, "search", "--name", "telerobot view"],
                env=env_with(DISPLAY=xvfb),
                capture_output=True,
                text=True,
            ).stdout.split(),
            10,
            "the window's X id",
        )[0]
        subprocess.run([xdotool, "windowsize", wid, "760", "380"], env=env_with(DISPLAY=xvfb), check=True)
        cells = wait_fills((760, 380), "the scene filling the window resized to 760x380")
        assert np.nanmax(cells) < 0.1
    finally:
        stop_proc(proc)


def test_view_without_display_exits_2_and_points_to_render():
    r = subprocess.run([PY, "-m", "telerobot", "view"], env=env_with(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "no display" in r.stderr and "telerobot render" in r.stderr and "--headless --snapshot" in r.stderr
    assert "Traceback" not in r.stderr


def test_view_with_a_dead_display_exits_2(tmp_path):
    r = subprocess.run(
        [PY, "-m", "telerobot", "view"], env=env_with(DISPLAY=":1999"), capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2, r.stderr
    assert "no display" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_headless_snapshot_of_the_live_view(publisher, tmp_path):
    png = tmp_path / "view.png"
    r = subprocess.run(
        view_cmd(publisher, "--headless", "--snapshot", str(png), "--width", "400", "--height", "300", "--wait", "30"),
        env=env_with(MUJOCO_GL="egl"),
        capture_output=True,
        text=True,
        timeout=80,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape == (300, 400, 3)
    assert iou(red_mask(img), predicted_red(Q_A, 400, 300)) > 0.6
    assert green_mask(img).sum() > 10


@pytest.mark.slow
def test_headless_without_publisher_fails_clearly(tmp_path):
    port = free_port()
    r = subprocess.run(
        [
            PY,
            "-m",
            "telerobot",
            "view",
            "--headless",
            "--snapshot",
            str(tmp_path / "v.png"),
            "--wait",
            "1",
            "--mode",
            "peer",
            "--listen",
            "tcp/127.0.0.1:0",
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--robot",
            f"nobody{os.getpid()}",
        ],
        env=env_with(MUJOCO_GL="egl"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1, r.stderr
    assert "no world/state or slave/state" in r.stderr and "Traceback" not in r.stderr


def test_scene_state_overlay_and_markers():
    from telerobot.viz.scene_pose import SceneState

    st = SceneState()
    assert not st.has_robot and st.markers().x_d is None
    st.set(
        "slave/state",
        SlaveState(
            q=Q_A,
            x_e=np.array([0.5, 0, 0]),
            x_d=np.array([0.5, 0.003, 0.004]),
            holding=True,
            d=0.25,
            alpha=0.5,
            stamp_ns=1_000_000_000,
        ),
    )
    s = st.status(now_ns=1_020_000_000)
    assert s["ee_error"] == pytest.approx(0.005, abs=1e-12)  # [m]
    assert s["latency"] == pytest.approx(0.020, abs=1e-12)  # [s]
    assert s["holds"] == 1 and s["holding"]
    labels, values = st.overlay(1_020_000_000)
    assert "5.0 mm" in values and "20.0 ms" in values and "HOLDING" in values and "250 mm" in values
    labels, values = st.overlay(1_020_000_000, clock="replay x1")
    assert labels.split("\n")[-1] == "clock" and values.split("\n")[-1] == "replay x1"
    with pytest.raises(Exception, match="not viewed"):
        st.set("slave/learning", None)


def test_shown_clock_is_recording_time_during_a_replay_and_wall_time_otherwise():
    """A timeline shows recording time while a replay plays; latency is on the wall clock."""
    from common.messages import ReplayClock
    from telerobot.viz.clock import STALE_S, ShownClock

    mono = [0]
    wall = 1_700_000_000_000_000_000
    clk = ShownClock(wall_ns=lambda: wall, mono_ns=lambda: mono[0])
    assert clk.now_ns() == wall and clk.describe() == "wall"
    rec = 5_000_000_000  # [ns] log time in the recording
    clk.on_replay_clock(ReplayClock(recording_ns=rec, rate=2.0))
    mono[0] = 100_000_000  # 0.1 s later at rate 2: 0.2 s of recording time
    assert clk.now_ns() == rec + 200_000_000 and clk.describe() == "replay x2"
    # a replayed slave/state recorded with a 7 ms delay is stamped with its send time less
    # those 7 ms (telerobot.recordings.replay): its latency on the wall clock is 7 ms
    from telerobot.viz.scene_pose import SceneState

    st = SceneState()
    st.set("slave/state", SlaveState(q=Q_A, stamp_ns=wall - 7_000_000))
    assert st.status(clk.wall_ns())["latency"] == pytest.approx(0.007, abs=1e-12)
    clk.on_replay_clock(ReplayClock(recording_ns=rec + 1, rate=1.0, paused=True), recv_mono_ns=mono[0])
    mono[0] += int(60e9)  # paused: frozen, however long
    assert clk.now_ns() == rec + 1 and clk.describe() == "replay paused"
    clk.on_replay_clock(ReplayClock(recording_ns=rec, rate=1.0), recv_mono_ns=mono[0])
    mono[0] += int((STALE_S + 0.1) * 1e9)  # playing but silent: the replay is over
    assert clk.now_ns() == wall and clk.replay is None
