"""`telerobot export` for Foxglove, read back by an independent reader.

The recording is written here with the project's RecordingWriter (real MCAP): slave/state
with random joint angles inside the limits (seeded), world/state with the left arm and
obstacles of every shape, collision pairs, superpixels and depth frames, and a scenario
config naming the Kinect's pose. The export is read with the ``mcap`` package and every
protobuf message decoded with classes built from the schema's own FileDescriptorSet
(google.protobuf), never with foxglove-sdk, which wrote it. Transforms are checked
against Pinocchio forward kinematics of the recorded q built straight from the URDF.
"""

from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from common.messages import (
    ArmCollision,
    CollisionInfo,
    DepthImage,
    Obstacle,
    SlaveState,
    Superpixels,
    WorldState,
)
from common.recording import RecordingWriter, read_recording
from common.robot_model import JOINT_LOWER, JOINT_UPPER, LEFT_NATURAL_POSTURE, model_path

PY = sys.executable
FOXGLOVE_SCHEMAS = {"foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.PointCloud"}
N_STATES = 60  # slave/state messages, 5 ms apart
KINECT = {"position": [2.3, -0.7, 0.8], "look_at": [0.55, -0.3, 0.25]}
OBSTACLES = (
    Obstacle(name="ball", shape="sphere", size=np.array([0.08, 0, 0]), pos=np.array([0.8, -0.3, 0.2])),
    Obstacle(
        name="crate",
        shape="box",
        size=np.array([0.1, 0.15, 0.05]),
        pos=np.array([0.7, 0.5, -0.2]),
        quat=np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)]),
    ),
    Obstacle(name="pole", shape="capsule", size=np.array([0.04, 0.3, 0]), pos=np.array([1.0, -0.6, 0.0])),
)


def recorded_q(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(JOINT_LOWER, JOINT_UPPER)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A recording with every viewed topic; returns (path, truth dict)."""
    d = tmp_path_factory.mktemp("fox")
    path = d / "src.mcap"
    rng = np.random.default_rng(19)
    truth: dict = {"slave": {}, "world": {}, "collision": {}}
    depth = np.zeros((24, 32), dtype="<u2")
    depth[4:20, 6:28] = rng.integers(600, 3000, size=(16, 22))
    config = {"perception": {"source": "kinect", "kinect": KINECT}}
    with RecordingWriter(path, metadata={"scenario": "fox-test", "config": config}, chunk_size=4096) as w:
        t = 1_000_000_000
        for i in range(N_STATES):
            t += 5_000_000
            q = recorded_q(rng)
            x_d = rng.uniform(-0.5, 0.9, size=3)
            ss = SlaveState(t=i * 0.005, q=q, x_d=x_d, x_e=x_d + 0.01)
            w.write("slave/state", ss.stamped(i + 1, t - 100_000).to_bytes(), t)
            truth["slave"][t] = ss
            if i % 4 == 0:
                t += 1_000
                q_left = LEFT_NATURAL_POSTURE + rng.normal(scale=0.2, size=7)
                obs = tuple(
                    Obstacle(name=o.name, shape=o.shape, size=o.size, pos=o.pos + 0.01 * i, quat=o.quat)
                    for o in OBSTACLES
                )
                ws = WorldState(t=i * 0.005, q_right=q, q_left=q_left, obstacles=obs)
                w.write("world/state", ws.stamped(i + 1, t).to_bytes(), t)
                truth["world"][t] = ws
                t += 1_000
                ci = CollisionInfo(
                    arms={
                        "right": ArmCollision(
                            p_cr=rng.normal(size=3), p_co=rng.normal(size=3), d=0.2, obstacle=True, links_above=3
                        ),
                        "left": ArmCollision(),
                    }
                )
                w.write("perception/collision", ci.stamped(i + 1, t).to_bytes(), t)
                truth["collision"][t] = ci
                t += 1_000
                sp = Superpixels(centroids=rng.normal(size=(6, 3)), sizes=np.ones(6, int), labels=rng.integers(0, 3, 6))
                w.write("perception/superpixels", sp.stamped(i + 1, t).to_bytes(), t)
                t += 1_000
                dm = DepthImage(width=32, height=24, fx=30.0, fy=30.0, cx=16.0, cy=12.0, data=depth.tobytes())
                w.write("perception/depth", dm.stamped(i + 1, t).to_bytes(), t)
        import msgpack

        bad = msgpack.packb({"v": 1, "seq": 999, "stamp_ns": 1, "q": "not angles"})
        assert w.write("slave/state", bad, t + 1)  # recorded, but undecodable: counted, left out
    truth["depth"] = depth
    return path, truth


def export(src, out, *extra) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "telerobot", "export", str(src), "--out", str(out), "--rate", "0", "--cloud-rate", "0", *extra],
        capture_output=True,
        text=True,
        timeout=120,
    )


def protobuf_decoder(schema):
    """A decoder built only from the schema record (FileDescriptorSet) of the file."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # add files once their dependencies are in
        added = [
            f for f in pending if all(dep in {p.name for p in fds.file if p not in pending} for dep in f.dependency)
        ]
        if not added:
            raise AssertionError(f"{schema.name}: unresolvable descriptor dependencies")
        for f in added:
            pool.Add(f)
            pending.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString


def read_export(path):
    """{topic: [(log_time, decoded)]}, attachments {name: data}, metadata, channels."""
    msgs: dict[str, list] = {}
    decoders = {}
    validators = {}
    channels = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            channels[channel.topic] = (channel.message_encoding, schema.name, schema.encoding)
            if schema.encoding == "protobuf":
                assert channel.message_encoding == "protobuf"
                dec = decoders.get(schema.id)
                if dec is None:
                    dec = decoders[schema.id] = protobuf_decoder(schema)
                value = dec(message.data)
            else:
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema", channel.topic
                v = validators.get(schema.id)
                if v is None:
                    sch = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(sch)
                    v = validators[schema.id] = jsonschema.Draft202012Validator(sch)
                value = json.loads(message.data)
                v.validate(value)
            msgs.setdefault(channel.topic, []).append((message.log_time, value))
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return msgs, attachments, meta, channels


@pytest.fixture(scope="module")
def exported(source, tmp_path_factory):
    src, _ = source
    out = tmp_path_factory.mktemp("out") / "fox.mcap"
    r = export(src, out)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "1 undecodable left out" in r.stdout
    return out, read_export(out)


def test_every_channel_is_a_well_known_foxglove_schema_or_json(exported):
    _, (msgs, _, meta, channels) = exported
    proto = {t for t, (enc, _, _) in channels.items() if enc == "protobuf"}
    assert {channels[t][1] for t in proto} == FOXGLOVE_SCHEMAS
    for t in ("/tf", "/scene/robot", "/scene/obstacles", "/scene/target", "/scene/collision", "/scene/superpixels"):
        assert channels[t][1] == "foxglove.SceneUpdate" or t == "/tf"
    assert channels["/tf"][1] == "foxglove.FrameTransforms"
    assert channels["/perception/cloud"][1] == "foxglove.PointCloud"
    for t, (enc, name, sch_enc) in channels.items():
        assert (enc, sch_enc) in (("protobuf", "protobuf"), ("json", "jsonschema")), t
        if enc == "json":
            assert name.startswith("telerobot.")
    json_topics = {t[1:] for t, (enc, _, _) in channels.items() if enc == "json"} - {"robot_description"}
    assert json_topics == {
        "slave/state",
        "world/state",
        "perception/collision",
        "perception/superpixels",
    }
    assert json.loads(meta["export"]["skipped"]) == {"slave/state": 1}


def test_every_link_transform_is_forward_kinematics_of_the_recorded_q(source, exported):
    import pinocchio as pin

    from common.kinematics import ArmKinematics
    from common.robot_model import arm_joints

    _, truth = source
    _, (msgs, _, _, _) = exported
    model = pin.buildModelFromUrdf(str(model_path()))  # straight from the file, not the export's code
    data = model.createData()
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    idx = {arm: [model.joints[model.getJointId(n)].idx_q for n in arm_joints(arm)] for arm in ("right", "left")}
    world_times = sorted(truth["world"])
    ee = ArmKinematics("right")
    tf = msgs["/tf"]
    assert len(tf) >= N_STATES  # --rate 0: one per slave/state (and per early world/state)
    checked = 0
    for log_ns, m in tf:
        if log_ns not in truth["slave"]:
            continue
        q_right = truth["slave"][log_ns].q
        before = [t for t in world_times if t <= log_ns]
        q_left = truth["world"][before[-1]].q_left if before else LEFT_NATURAL_POSTURE
        q = pin.neutral(model)
        q[idx["right"]], q[idx["left"]] = q_right, q_left
        pin.framesForwardKinematics(model, data, q)
        parent = {}
        local = {}
        for tr in m.transforms:
            assert tr.timestamp.seconds * 10**9 + tr.timestamp.nanos == log_ns
            r = tr.rotation
            quat = pin.Quaternion(r.w, r.x, r.y, r.z)
            assert abs(quat.norm() - 1.0) < 1e-12
            parent[tr.child_frame_id] = tr.parent_frame_id
            local[tr.child_frame_id] = pin.SE3(
                quat.toRotationMatrix(), np.array([tr.translation.x, tr.translation.y, tr.translation.z])
            )
        assert set(links) - {"base"} <= set(local), set(links) - set(local)
        for link in links:
            pose = pin.SE3.Identity()
            f = link
            while f != "base":
                pose = local[f] * pose
                f = parent[f]
            truth_pose = data.oMf[model.getFrameId(link)]
            assert np.abs(pose.translation - truth_pose.translation).max() < 1e-9, link  # [m]
            assert np.abs(pose.rotation - truth_pose.rotation).max() < 1e-9, link
            if link == "right_gripper":  # and the controller's own EE (reduced model)
                assert np.abs(pose.translation - ee.ee_position(q_right)).max() < 1e-9
        kin = local["kinect"]  # base -> kinect from the scenario's Kinect pose
        from perception.kinect import KinectConfig

        np.testing.assert_allclose(kin.homogeneous, KinectConfig(**KINECT).pose(), atol=1e-9)
        checked += 1
    assert checked == N_STATES


def test_obstacles_target_and_collision_match_the_recording(source, exported):
    _, truth = source
    _, (msgs, _, _, _) = exported
    seen = 0
    for log_ns, upd in msgs["/scene/obstacles"]:
        ws = truth["world"][log_ns]
        ents = {e.id: e for e in upd.entities}
        assert set(ents) == {f"obstacle/{o.name}" for o in ws.obstacles}
        assert [d.type for d in upd.deletions] == [1]  # ALL, then the current obstacles
        for ob in ws.obstacles:
            e = ents[f"obstacle/{ob.name}"]
            assert e.frame_id == "base"
            prim = {"sphere": e.spheres, "box": e.cubes, "capsule": e.cylinders}[ob.shape][0]
            p = prim.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], ob.pos, atol=1e-12)
            s = prim.size
            want = {
                "sphere": [2 * ob.size[0]] * 3,
                "box": 2 * ob.size,
                "capsule": [2 * ob.size[0]] * 2 + [2 * ob.size[1]],
            }
            np.testing.assert_allclose([s.x, s.y, s.z], want[ob.shape], atol=1e-12)
            o = prim.pose.orientation
            np.testing.assert_allclose([o.w, o.x, o.y, o.z], ob.quat / np.linalg.norm(ob.quat), atol=1e-12)
        seen += 1
    assert seen == len(truth["world"])
    targets = dict(msgs["/scene/target"])
    assert set(targets) == set(truth["slave"])
    for log_ns, ss in truth["slave"].items():
        ents = {e.id: e for e in targets[log_ns].entities}
        p = ents["x_d"].spheres[0].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], ss.x_d, atol=1e-12)
    for log_ns, upd in msgs["/scene/collision"]:
        arm = truth["collision"][log_ns].arms["right"]
        (e,) = upd.entities
        pts = [[q.x, q.y, q.z] for q in e.lines[0].points]
        np.testing.assert_allclose(pts, [arm.p_cr, arm.p_co], atol=1e-12)


def test_cloud_superpixels_and_the_robot_model(source, exported):
    import struct

    from perception.kinect import Intrinsics, depth_to_points
    from telerobot.viz.meshes import PACKAGE_URL, mesh_files

    _, truth = source
    _, (msgs, attachments, _, _) = exported
    cloud = msgs["/perception/cloud"]
    assert len(cloud) == len(truth["world"])  # one per depth frame at --cloud-rate 0
    c = cloud[0][1]
    assert c.frame_id == "kinect" and c.point_stride == 12 and [f.name for f in c.fields] == ["x", "y", "z"]
    pts = np.frombuffer(c.data, dtype="<f4").reshape(-1, 3)
    want, _ = depth_to_points(truth["depth"], Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0), stride=2)
    np.testing.assert_allclose(pts, want, atol=1e-6)  # float32 of metres
    sp = msgs["/scene/superpixels"][0][1]
    assert len(sp.entities[0].spheres) == 6
    ((_, robot),) = msgs["/scene/robot"]
    links = {e.frame_id for e in robot.entities}
    assert {
        "torso",
        "pedestal",
        "head",
        "screen",
        "right_upper_shoulder",
        "left_wrist",
        "r_gripper_l_finger_tip",
    } <= links
    assert all(e.frame_locked for e in robot.entities)
    models = [m for e in robot.entities for m in e.models]
    assert len(models) >= 45 and all(m.media_type == "model/stl" for m in models)
    for m in models[:5]:  # binary STL: 80-byte header, count, 50 bytes per triangle
        (n,) = struct.unpack_from("<I", m.data, 80)
        assert len(m.data) == 84 + 50 * n and n > 0
    assert attachments["baxter.urdf"] == model_path().read_bytes()
    assert {PACKAGE_URL + n for n in mesh_files()} <= set(attachments)
    ((_, desc),) = msgs["/robot_description"]
    assert desc["data"] == model_path().read_text()


@pytest.mark.slow
def test_topic_filter_keeps_only_matching_topics(source, tmp_path):
    src, truth = source
    for extra, want in (
        (["--json", "--topics", "slave/*"], {"slave/state"}),
        (["--json", "--topics", "world/state,perception/collision"], {"world/state", "perception/collision"}),
        (["--topics", "**/state"], {"slave/state", "world/state"}),
    ):
        out = tmp_path / "f.mcap"
        r = export(src, out, *extra)
        assert r.returncode == 0, r.stderr[-2000:]
        msgs, _, _, _ = read_export(out)
        plain = {t.lstrip("/") for t, v in msgs.items() if isinstance(v[0][1], dict)} - {"robot_description"}
        assert plain == want, extra
        if "slave/state" in want:
            assert len(msgs["slave/state" if "--json" in extra else "/slave/state"]) == N_STATES
        out.unlink()
    r = export(src, tmp_path / "n.mcap", "--topics", "master/*")
    assert r.returncode == 2 and "matches none" in r.stderr and "slave/state" in r.stderr
    r = export(src, tmp_path / "n.mcap", "--topics", "[[")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


def test_missing_output_folder_is_an_error_and_nothing_is_left(source, tmp_path):
    src, _ = source
    for extra in ([], ["--json"]):
        r = export(src, tmp_path / "no" / "such" / "out.mcap", *extra)
        assert r.returncode == 1, r.stderr
        assert "does not exist" in r.stderr and "Traceback" not in r.stderr
        assert not (tmp_path / "no").exists()


def test_an_error_mid_export_leaves_no_output(source, tmp_path, monkeypatch):
    from common.errors import TelerobotError
    from telerobot.recordings import export as ex
    from telerobot.viz import foxglove_scene

    src, _ = source
    calls = [0]
    real = foxglove_scene.FoxgloveScene.feed

    def failing(self, topic, msg, log_ns):
        calls[0] += 1
        if calls[0] == 40:
            raise TelerobotError("disk full (simulated)")
        return real(self, topic, msg, log_ns)

    monkeypatch.setattr(foxglove_scene.FoxgloveScene, "feed", failing)
    with pytest.raises(TelerobotError, match="simulated"):
        ex.export_foxglove(read_recording(src), tmp_path / "out.mcap")
    assert calls[0] == 40 and list(tmp_path.iterdir()) == []


def test_the_shipped_layout_names_only_channels_the_export_has(exported):
    """docs/foxglove-layout.json: a 3D panel on the export's scene topics, joint, envelope
    and distance/alpha plots whose message paths name exported topics and fields."""
    from pathlib import Path

    from common.messages import SlaveState, WorldState

    _, (msgs, _, _, channels) = exported
    layout = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    kinds = sorted(k.split("!")[0] for k in panels)
    assert kinds == ["3D", "Plot", "Plot", "Plot"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= set(channels) and three_d["followTf"] == "base"
    fields = {"/slave/state": SlaveState, "/world/state": WorldState}
    for key, panel in panels.items():
        for p in panel.get("paths", []):
            topic, _, rest = p["value"].partition(".")
            assert topic in channels, (key, p["value"])
            name = rest.split("[")[0].split(".")[0]
            assert name in fields[topic].__dataclass_fields__, (key, p["value"])

    # every panel id is placed in the layout tree
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
