"""`ppc simulate` of a robot scene with `--rerun save:`: the recording read back moves the arm.

The joint transforms under world/robot/joints/ are composed here, from the file alone, into the
tool position, which must land on the recorded end-effector path (and the end effector on the
target); the joint angles they encode stay within the URDF's ranges and start at the scene's."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from motion.robot.model import load_robot
from pipeline.recording import EE, ROBOT, read_recording, summarize_recording

REPO = Path(__file__).resolve().parents[3]
JOINTS = f"{ROBOT}/joints"


def rotation(quat_xyzw):
    x, y, z, w = np.asarray(quat_xyzw, dtype=float).reshape(4) / np.linalg.norm(quat_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_recording_of_paper_a_on_the_arm_moves_the_joints_to_the_target(tmp_path):
    scene = json.loads((REPO / "data" / "scenes" / "paper_a_robot.json").read_text())
    scene["duration"] = 58.0  # within tolerance from 56.0 s; the full file settles at 71 s
    scene_path, rrd = tmp_path / "paper_a_robot.json", tmp_path / "arm.rrd"
    scene_path.write_text(json.dumps(scene))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.cli",
            "simulate",
            str(scene_path),
            "--json",
            "--rerun",
            f"save:{rrd}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["reached"] is True and summary["recording"] == str(rrd)

    s = summarize_recording(rrd)
    target = np.array(scene["target"])
    assert s.reached is True and s.summary["robot"] == "lwr4plus"
    assert np.linalg.norm(np.array(s.final_ee) - target) < scene["tolerance"]

    robot = load_robot("lwr4plus")
    entities = read_recording(rrd)
    assert sorted(n for n in entities if n.startswith(JOINTS + "/")) == sorted(
        f"{JOINTS}/{j}" for j in robot.joint_names
    )
    ee = entities[EE]
    ee_times, ee_points = (
        np.array(ee.times),
        [np.asarray(p).reshape(3) for p in ee.components["Points3D:positions"]],
    )
    order = np.argsort(ee_times)
    ee_times, ee_points = ee_times[order], np.array(ee_points)[order]
    assert len(ee_times) > 2000  # one sample every 20 ms over 58 s

    per_joint = []  # (times, angles, rotations, translations) per joint, time order
    for j, name in enumerate(robot.joint_names, start=1):
        e = entities[f"{JOINTS}/{name}"]
        assert e.rows() == len(ee_times)
        assert set(e.values("Transform3D:child_frame")) == {f"link_{j}"}
        times = np.array(sorted(e.times))
        rots = [rotation(q) for q in e.values("Transform3D:quaternion")]
        trans = [np.asarray(t, dtype=float).reshape(3) for t in e.values("Transform3D:translation")]
        origin = robot.model.jointPlacements[j]  # the URDF <origin>: the joint turns about z after it
        assert np.allclose(trans, origin.translation, atol=1e-6)
        angles = np.array([np.arctan2(*(origin.rotation.T @ r)[[1, 0], 0]) for r in rots])
        per_joint.append((times, angles, rots, trans))
        assert np.array_equal(times, ee_times)
    angles = np.array([a for _, a, _, _ in per_joint]).T  # (samples, 7) rad
    assert np.all(angles >= robot.lower - 1e-5) and np.all(angles <= robot.upper + 1e-5)
    assert np.allclose(
        np.degrees(angles[0]), scene["robot"]["start_joints_deg"], atol=0.1
    )  # 1 ms after the start
    assert np.ptp(angles, axis=0).max() > np.radians(20)  # the arm really moves

    # compose base -> link_7 -> tool from the recorded transforms: it must be the recorded end effector
    tool = robot.model.frames[robot.tool_frame_id].placement  # fixed, in link_7 (joint a7) frame
    for k in np.linspace(0, len(ee_times) - 1, 12).astype(int):
        rot, pos = np.eye(3), np.zeros(3)
        for _, _, rots, trans in per_joint:
            pos, rot = pos + rot @ trans[k], rot @ rots[k]
        assert np.linalg.norm(pos + rot @ tool.translation - ee_points[k]) < 1e-4  # float32 in the file
    assert np.linalg.norm(ee_points[-1] - target) < scene["tolerance"]
