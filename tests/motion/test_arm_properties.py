"""Property tests over random whole-arm scenes of the judged kind: the tool's path is free, a link
would collide (the tool-only reference run puts one inside an obstacle), 1-3 obstacles among
ellipsoids, rotated boxes and a table slab, on the LWR4+ (orientation held and free) and the Panda.

Properties: the certified clearance of every link to every obstacle is above zero at every recorded
sample (evaluated sample by sample, independently of the controller), the tool never enters an
obstacle, and the target is reached on nearly all scenes."""

from __future__ import annotations

import numpy as np
import pytest

from motion.robot.model import load_robot
from motion.scenes.arm_suite import make_scene
from motion.scenes.scene import parse_scene
from motion.scenes.simulate import simulate
from motion.superellipsoid import Superellipsoid, quaternion_to_matrix

CASES = [
    (arm, kind, seed)
    for arm, kinds in (
        ("lwr_hold", ("box", "table", "sphere")),
        ("lwr_free", ("box", "shelf", "table")),
        ("panda", ("box", "sphere", "shelf")),
    )
    for kind in kinds
    for seed in (101, 202)
]
reached: list[bool] = []


def _distractor(doc: dict, rng: np.random.Generator) -> None:
    """Add a rotated box somewhere near the reach that neither touches the start or goal arm nor
    comes within 0.1 m of the straight tool path (a third obstacle, when one fits)."""
    robot = load_robot(doc["robot"]["model"])
    q0 = np.radians(doc["robot"]["start_joints_deg"])
    start, target = np.array(doc["start"]), np.array(doc["target"])
    line = start + np.linspace(0, 1, 50)[:, None] * (target - start)
    for _ in range(50):
        quat = rng.normal(size=4)
        centre = start + rng.uniform(-0.4, 0.4, 3)
        shape = Superellipsoid(
            np.round(centre, 4),
            np.round(rng.uniform(0.03, 0.07, 3), 4),
            exponent=2,
            rotation=quaternion_to_matrix(quat),
        )
        if shape.level(robot.reach_center) < 1.5 or robot.link_clearance(q0, [shape]).min() < 0.05:
            continue
        if np.min(np.linalg.norm(line - shape.center, axis=1)) - np.linalg.norm(shape.semi_axes) < 0.1:
            continue
        doc["obstacles"].append(
            {"id": "extra", "center": shape.center.tolist(), "semi_axes": shape.semi_axes.tolist(), "m": 2,
             "rotation": (np.asarray(quat) / np.linalg.norm(quat) * np.sign(quat[0] or 1)).round(6).tolist()}
        )  # fmt: skip
        return


@pytest.mark.parametrize("arm, kind, seed", CASES)
def test_every_link_stays_out_of_every_obstacle(arm, kind, seed):
    doc = next((d for k in range(4) if (d := make_scene(arm, kind, seed + 1000 * k)) is not None), None)
    if doc is None:
        pytest.skip(f"no scene of kind {kind} could be placed for {arm} with seed {seed}")
    _distractor(doc, np.random.default_rng(seed))
    scene = parse_scene(doc)
    result = simulate(scene, "ppc-arm")
    s = result.summary
    robot = load_robot(scene.robot.model)
    shapes = [so.obstacle.shape for so in scene.obstacles]
    t = result.times
    present = np.stack(
        [(t >= so.appear_at) & (t < (so.vanish_at or np.inf)) for so in scene.obstacles], axis=1
    )
    every = robot.path_clearance(result.joints, shapes, present, check_every=1)
    assert every.clearance > 0, f"{scene.name}: link {every.link} at sample {every.sample}: {every.clearance}"
    assert not s["penetrated"] and s["joint_limit_violations"] == 0
    reached.append(bool(s["reached"]))


def test_nearly_all_reached():
    if len(reached) < 8:
        pytest.skip("run with the scene cases")
    assert np.mean(reached) >= 0.85, reached
