"""`telerobot render` and the offscreen frames (MUJOCO_GL=egl, Mesa on the CPU).

One short recording is made once per module with ``telerobot run`` on a scenario written
here: the arm holds still (``controller.mode = "hold"``) while a ball passes in front of
it, so keyframes must differ and perception's truth collision pair is drawn.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from common.messages import Obstacle, Superpixels, WorldState  # noqa: E402

PY = sys.executable
FPS = 10.0
W, H = 320, 240
SCENARIO = """
name = "ball_past_arm"
description = "a ball passes in front of the held arm"
duration_s = 1.0
[master]
input = "none"
[controller]
mode = "hold"
[perception]
source = "truth"
[[obstacles]]
name = "ball"
shape = "sphere"
size = [0.08]
path = [[0.0, 0.9, -0.9, 0.2], [1.0, 0.9, 0.3, 0.2]]
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("render")
    (d / "ball.toml").write_text(SCENARIO)
    r = subprocess.run(
        [PY, "-m", "telerobot", "run", str(d / "ball.toml"), "--out", str(d / "run"), "--no-figures", "--quiet"],
        capture_output=True,
        text=True,
        timeout=80,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return d / "run" / "recording.mcap"


def render(*args: str, timeout: float = 80) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "telerobot", "render", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )


def tiles(png: Path, n: int, width: int = W) -> list[np.ndarray]:
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"))
    gap = 4
    assert img.shape == (H, n * width + (n - 1) * gap, 3)
    return [img[:, i * (width + gap) : i * (width + gap) + width] for i in range(n)]


@pytest.mark.slow
def test_render_writes_a_strip_of_moving_frames_and_an_animation_of_the_run(recording, tmp_path):
    from PIL import Image

    from common.recording import read_recording

    out = tmp_path / "out"
    r = render(
        str(recording), "--out", str(out), "--frames", "4", "--fps", str(FPS), "--width", str(W), "--height", str(H)
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "frame 4/4" in r.stderr  # progress on stderr
    ts = tiles(out / "keyframes.png", 4)
    below_caption = [t[H // 6 :].astype(int) for t in ts]  # the captions differ anyway: compare the scene
    for a, b in zip(below_caption, below_caption[1:]):
        changed = np.abs(a - b).sum(axis=2) > 30
        assert changed.sum() > 200, "consecutive keyframes should differ as the ball moves"
    duration = read_recording(recording).duration_s
    gif = Image.open(out / "animation.gif")
    assert abs(gif.n_frames - duration * FPS) <= 1.0 + 1e-9, (gif.n_frames, duration)
    assert gif.size == (W, H)
    total_ms = 0
    for i in range(gif.n_frames):
        gif.seek(i)
        total_ms += gif.info["duration"]
    assert abs(total_ms / 1000.0 - duration) <= 1.0 / FPS + 1e-9


@pytest.mark.slow
def test_render_at_chosen_times_strip_only(recording, tmp_path):
    r = render(
        str(recording),
        "--out",
        str(tmp_path),
        "--times",
        "0,0.5",
        "--format",
        "none",
        "--width",
        str(W),
        "--height",
        str(H),
        "--quiet",
        "--camera",
        "front",
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr == ""
    a, b = tiles(tmp_path / "keyframes.png", 2)
    assert not (tmp_path / "animation.gif").exists()
    assert np.abs(a[H // 6 :].astype(int) - b[H // 6 :].astype(int)).sum() > 0


@pytest.mark.slow
def test_keyframe_strip_api_for_report(recording, tmp_path):
    from common.recording import read_recording
    from telerobot.viz.render import keyframe_strip

    p = keyframe_strip(read_recording(recording), tmp_path / "sub" / "strip.png", frames=3, width=W, height=H)
    assert p == tmp_path / "sub" / "strip.png" and p.is_file()
    tiles(p, 3)
    assert keyframe_strip(str(recording), tmp_path / "s2.png", frames=2, width=W, height=H).is_file()


@pytest.mark.parametrize("content", [b"", b"not an mcap at all" * 100, b"\x89MCAP0\r\n" + b"\x01" * 500])
def test_corrupt_recording_is_a_clear_error(tmp_path, content):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    r = render(str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr
    assert "telerobot render: error:" in r.stderr and "bad.mcap" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "keyframes.png").exists()


@pytest.mark.slow
def test_missing_file_and_bad_flags(tmp_path):
    r = render(str(tmp_path / "nope.mcap"), "--out", str(tmp_path))
    assert r.returncode == 1 and "no such recording" in r.stderr
    for flags in (["--fps", "0"], ["--times", "a,b"], ["--camera", "sideways"], ["--width", "5"]):
        r = render(str(tmp_path / "nope.mcap"), "--out", str(tmp_path), *flags)
        assert r.returncode == 2, (flags, r.stderr)
        assert "Traceback" not in r.stderr


def test_markers_and_obstacle_shapes_on_the_view_model():
    import mujoco

    from telerobot.viz.scene_pose import Markers, ViewModel, add_markers

    vm = ViewModel(obstacle_slots=3)
    obs = (
        Obstacle(name="b", shape="box", size=np.array([0.1, 0.2, 0.3]), pos=np.array([1.0, 0.0, 0.0])),
        Obstacle(name="c", shape="capsule", size=np.array([0.05, 0.2, 0.0]), pos=np.array([0.0, 1.0, 0.0])),
    )
    vm.apply_world(WorldState(q_right=np.zeros(7), q_left=np.zeros(7), obstacles=obs, payload_kg=1.3))
    vm.forward()
    m = vm.model
    g0, g1, g2 = (m.geom(f"view_obstacle_{i}").id for i in range(3))
    assert m.geom_type[g0] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_type[g1] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(vm.data.geom_xpos[g0], [1.0, 0.0, 0.0], atol=1e-12)
    assert m.geom_rgba[g2, 3] == 0.0 and m.geom_group[g2] == 5  # unused slot hidden
    assert m.geom_rgba[m.geom("view_payload").id, 3] > 0  # payload shown
    # the view's EE is the arm's FK (Pinocchio, same URDF) to 1e-9 m
    from common.kinematics import ArmKinematics

    np.testing.assert_allclose(vm.ee_position(), ArmKinematics("right").ee_position(np.zeros(7)), atol=1e-9)

    scn = mujoco.MjvScene(m, maxgeom=100)
    sp = Superpixels(
        centroids=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), sizes=np.array([5, 5, 5]), labels=np.array([0, 1, 2])
    )
    n = add_markers(scn, Markers(x_d=np.zeros(3), p_cr=np.zeros(3), p_co=np.ones(3), superpixels=sp))
    assert n == 1 + 3 + 2  # target, p_cr + p_co + line, non-background superpixels
    assert add_markers(scn, Markers(superpixels=sp, show_background=True), reset=True) == 3
    small = mujoco.MjvScene(m, maxgeom=2)
    assert add_markers(small, Markers(x_d=np.zeros(3), p_cr=np.zeros(3), p_co=np.ones(3))) == 2  # full: stops


@pytest.mark.slow
def test_strip_works_when_mujoco_was_imported_first_without_a_display(recording, tmp_path):
    """telerobot report may import mujoco before telerobot.viz.render: still renders (on EGL)."""
    code = (
        "import mujoco, sys\n"
        "from telerobot.viz.render import keyframe_strip\n"
        f"print(keyframe_strip({str(recording)!r}, {str(tmp_path / 'k.png')!r}, frames=2, width={W}, height={H}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    tiles(tmp_path / "k.png", 2)


def robot_silhouette(fr, state) -> tuple[np.ndarray, np.ndarray]:
    """(robot pixels, of which drawn by a mesh geom) of a segmentation render of ``state``."""
    import mujoco

    state.pose(fr.vm)
    fr._r.enable_segmentation_rendering()
    try:
        fr._r.update_scene(fr.vm.data, fr._cam, fr._opt)
        seg = fr._r.render()
    finally:
        fr._r.disable_segmentation_rendering()
    m = fr.vm.model
    is_geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
    ids = np.where(is_geom, seg[..., 0], 0)
    body = m.geom_bodyid[ids]
    robot = is_geom & (body > 0) & (m.body_mocapid[body] < 0)  # not the floor (world), not an obstacle slot
    return robot, robot & (m.geom_type[ids] == mujoco.mjtGeom.mjGEOM_MESH)


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["oblique", "front", "right"])
def test_the_render_draws_baxters_meshes_not_the_capsules(camera):
    """The silhouette of the meshes differs from the capsules' (IoU measured 0.61-0.68 at
    480x360 in the three presets) yet is the same robot in the same place."""
    from common.robot_model import LEFT_NATURAL_POSTURE, NATURAL_POSTURE
    from telerobot.viz.render import FrameRenderer
    from telerobot.viz.scene_pose import SceneState

    st = SceneState()
    st.set("world/state", WorldState(q_right=NATURAL_POSTURE.copy(), q_left=LEFT_NATURAL_POSTURE.copy()))
    with FrameRenderer(W, H, camera=camera) as fr:
        assert fr.vm.robot_style == "mesh", "the meshes did not load (see telerobot.viz.meshes)"
        mesh, by_mesh = robot_silhouette(fr, st)
    with FrameRenderer(W, H, camera=camera, robot_style="capsules") as fr:
        caps, caps_by_mesh = robot_silhouette(fr, st)
    assert mesh.sum() > 0.05 * W * H and caps.sum() > 0.05 * W * H
    assert by_mesh.sum() > 0.95 * mesh.sum(), "the robot is not drawn by its meshes"
    assert caps_by_mesh.sum() == 0
    iou = (mesh & caps).sum() / (mesh | caps).sum()
    assert 0.4 < iou < 0.85, iou


def test_markers_contrast_with_the_robot_and_the_obstacles():
    """No marker colour is near a robot part's or the obstacles' colour (RGB distance >
    0.45 of 1), and superpixels drawn over the arm change the pixels under them a lot."""
    from common.kinematics import ArmKinematics
    from common.robot_model import LEFT_NATURAL_POSTURE, NATURAL_POSTURE
    from telerobot.viz.meshes import visuals
    from telerobot.viz.render import FrameRenderer
    from telerobot.viz.scene_pose import OBSTACLE_RGBA, SceneState
    from telerobot.viz.style import MARKER_RGBA

    under = [v.rgba[:3] for v in visuals()] + [OBSTACLE_RGBA[:3]]
    for name, rgba in MARKER_RGBA.items():
        if name == "sp_background":
            continue  # grey and see-through on purpose: the background is context, not a finding
        d = min(np.linalg.norm(np.subtract(rgba[:3], u)) for u in under)
        assert d > 0.45, (name, rgba, d)
    old_red = (0.9, 0.3, 0.3)  # the superpixel colour that vanished on the red arm
    assert min(np.linalg.norm(np.subtract(old_red, u)) for u in under) < 0.45  # the check would catch it

    st = SceneState()
    st.set("world/state", WorldState(q_right=NATURAL_POSTURE.copy(), q_left=LEFT_NATURAL_POSTURE.copy()))
    with FrameRenderer(W, H, superpixels=True) as fr:
        plain = fr.render(st)
        cam = fr._r.scene.camera[0]
        eye = np.asarray(cam.pos, dtype=float)
        pts = ArmKinematics("right").joint_points(NATURAL_POSTURE)[1:]
        towards = (eye - pts) / np.linalg.norm(eye - pts, axis=1, keepdims=True)
        on_arm = pts + 0.12 * towards  # in front of the arm as the camera sees it
        st.set("perception/superpixels", Superpixels(centroids=on_arm, sizes=np.ones(7, int), labels=np.ones(7, int)))
        marked = fr.render(st)
        robot, _ = robot_silhouette(fr, st)
    changed = np.abs(marked.astype(int) - plain.astype(int)).sum(axis=2)
    drawn = changed > 30
    assert drawn.sum() > 20, "no superpixel marker was drawn"
    assert robot[drawn].mean() > 0.5, "the markers are not over the arm"
    assert np.median(changed[drawn & robot]) > 200, "robot superpixels barely stand out from the arm"
