"""Wire protocol v1: round trips, the documented JSON keys, and strict rejection naming the field."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.avoidance import Obstacle
from motion.superellipsoid import Superellipsoid
from pipeline.protocol import (
    RGBD_HEADER,
    SCHEMA,
    JointCommand,
    JointState,
    Keys,
    ObstacleSet,
    ProtocolError,
    RGBDMessage,
    State,
    Target,
    obstacle_from_wire,
    obstacle_to_wire,
)

BOX = Superellipsoid.from_quaternion([0.5, -0.1, 0.12], [0.04, 0.06, 0.1], 4.0, [0.9659, 0.0, 0.0, 0.2588])
TABLE = Superellipsoid([0.6, 0.0, -0.02], [0.4, 0.3, 0.02], 2.0)


def _set() -> ObstacleSet:
    return ObstacleSet(
        (Obstacle("table", TABLE), Obstacle("box", BOX, gain=0.01, eta=0.2)),
        seq=7,
        frame=3,
        stamp=10.5,
        sent=10.6,
        source="perception",
    )


def test_keys_under_prefix() -> None:
    k = Keys()
    assert (k.obstacles, k.target, k.state, k.joint_command, k.joint_state, k.rgbd) == (
        "ppc/obstacles", "ppc/target", "ppc/state", "ppc/joint_command", "ppc/joint_state", "ppc/rgbd/**",
    )  # fmt: skip
    assert Keys("lab/arm1").state == "lab/arm1/state"
    assert Keys().alive("motion") == "ppc/alive/motion" and Keys().rgbd_camera("front") == "ppc/rgbd/front"
    for bad in ("", "ppc/", "/ppc", "ppc/*", "a//b", "p$c"):
        with pytest.raises(ProtocolError, match="prefix"):
            Keys(bad)


def test_obstacle_set_round_trip_and_documented_keys() -> None:
    msg = _set()
    raw = msg.to_bytes()
    d = json.loads(raw)
    assert d["schema"] == SCHEMA == 1
    assert set(d) == {"schema", "seq", "frame", "stamp", "sent", "source", "obstacles"}
    assert d["obstacles"][0] == {
        "id": "table",
        "center": [0.6, 0.0, -0.02],
        "semi_axes": [0.4, 0.3, 0.02],
        "m": 2.0,
        "gain": 0.02,
        "eta": 0.1,
    }
    assert len(d["obstacles"][1]["rotation"]) == 4
    back = ObstacleSet.from_bytes(raw)
    assert (back.seq, back.frame, back.stamp, back.sent, back.source) == (7, 3, 10.5, 10.6, "perception")
    assert back.ids() == ["table", "box"]
    b = back.obstacles[1]
    assert (b.gain, b.eta) == (0.01, 0.2)
    pts = np.random.default_rng(1).normal(BOX.center, 0.1, (200, 3))
    assert np.allclose(b.shape.level(pts), BOX.level(pts))


def test_wire_obstacle_is_a_scene_obstacle() -> None:
    """The same keys as scene files: a scene's obstacle entry parses to the same shape."""
    from motion.scenes.scene import parse_scene

    entry = {
        "id": "1",
        "center": [-0.47, 0.0, 0.185],
        "semi_axes": [0.06, 0.075, 0.135],
        "m": 1,
        "gain": 0.01,
        "eta": 0.1,
    }
    scene = parse_scene(
        {"name": "s", "space": "task", "start": [0, 0.5, 0.2], "target": [0, -0.5, 0.2], "obstacles": [entry]}
    )
    ours = obstacle_from_wire(entry)
    theirs = scene.obstacles[0].obstacle
    assert ours.id == theirs.id and ours.gain == theirs.gain and ours.eta == theirs.eta
    assert np.allclose(ours.shape.center, theirs.shape.center) and np.allclose(
        ours.shape.semi_axes, theirs.shape.semi_axes
    )
    assert obstacle_from_wire(obstacle_to_wire(ours)).shape.exponent == 1.0


def test_defaults_for_optional_obstacle_fields() -> None:
    o = obstacle_from_wire({"id": "a", "center": [0, 0, 0], "semi_axes": [1, 2, 3]})
    assert (o.shape.exponent, o.gain, o.eta) == (1.0, 0.02, 0.1)
    assert o.shape.is_axis_aligned


def _obstacles_payload(**over: object) -> bytes:
    d = json.loads(_set().to_bytes())
    for k, v in over.items():
        if k.startswith("o1_"):
            d["obstacles"][1][k[3:]] = v
        else:
            d[k] = v
    return json.dumps(d).encode()


BAD_OBSTACLES = [
    (b"{not json", "parse", ""),
    (b"\xff\xfe\x00", "parse", ""),
    (b"[1, 2]", "type", ""),
    (b'{"seq": 1, "obstacles": []}', "schema", "schema"),
    (b'{"schema": 2, "seq": 1, "obstacles": []}', "schema", "schema"),
    (b'{"schema": "1", "seq": 1, "obstacles": []}', "schema", "schema"),
    (b'{"schema": 1, "obstacles": []}', "missing", "obstacles.seq"),
    (b'{"schema": 1, "seq": 1, "obstacles": {}}', "type", "obstacles"),
    (b'{"schema": 1, "seq": -1, "obstacles": []}', "value", "obstacles.seq"),
    (b'{"schema": 1, "seq": 1.5, "obstacles": []}', "type", "obstacles.seq"),
    (b'{"schema": 1, "seq": 1, "obstacles": [], "extra": 1}', "value", "obstacles.extra"),
    (_obstacles_payload(o1_center=[0, 0]), "length", "obstacles.obstacles[1].center"),
    (_obstacles_payload(o1_semi_axes=[1, 1, 1, 1]), "length", "obstacles.obstacles[1].semi_axes"),
    (_obstacles_payload(o1_semi_axes=[1, 0, 1]), "value", "obstacles.obstacles[1].semi_axes[1]"),
    (
        _obstacles_payload(o1_center=[0, 0, 12345.5]).replace(b"12345.5", b"1e999"),
        "nonfinite",
        "obstacles.obstacles[1].center[2]",
    ),
    (_obstacles_payload(o1_center=[0, "x", 0]), "type", "obstacles.obstacles[1].center[1]"),
    (_obstacles_payload(o1_center=[0, 10**400, 0]), "nonfinite", "obstacles.obstacles[1].center[1]"),
    (_obstacles_payload(o1_center=[0, True, 0]), "type", "obstacles.obstacles[1].center[1]"),
    (_obstacles_payload(o1_m=0.5), "value", "obstacles.obstacles[1].m"),
    (_obstacles_payload(o1_rotation=[0, 0, 0, 0]), "value", "obstacles.obstacles[1].rotation"),
    (_obstacles_payload(o1_rotation=[1, 0, 0]), "length", "obstacles.obstacles[1].rotation"),
    (_obstacles_payload(o1_gain=-1), "value", "obstacles.obstacles[1].gain"),
    (_obstacles_payload(o1_id=""), "value", "obstacles.obstacles[1].id"),
    (_obstacles_payload(o1_id=5), "type", "obstacles.obstacles[1].id"),
    (_obstacles_payload(o1_id="table"), "value", "obstacles"),  # duplicate id
    (_obstacles_payload(o1_colour=1), "value", "obstacles.obstacles[1].colour"),
]


@pytest.mark.parametrize("payload, reason, field", BAD_OBSTACLES)
def test_malformed_obstacles_are_rejected_naming_the_field(payload: bytes, reason: str, field: str) -> None:
    with pytest.raises(ProtocolError) as err:
        ObstacleSet.from_bytes(payload)
    assert err.value.reason == reason
    assert err.value.field == field
    assert str(err.value).startswith("obstacles")
    if field:
        assert field in str(err.value)


def test_nan_literal_is_rejected() -> None:
    raw = _set().to_bytes().replace(b'"stamp":10.5', b'"stamp":NaN')
    with pytest.raises(ProtocolError, match="NaN") as err:
        ObstacleSet.from_bytes(raw)
    assert err.value.reason == "nonfinite"


def test_sender_refuses_nonfinite() -> None:
    with pytest.raises(ProtocolError, match="target.position"):
        Target(np.array([0.0, np.nan, 0.0])).to_bytes()
    with pytest.raises(ProtocolError, match="joint_command.velocities: expected 2"):
        JointCommand(np.zeros(2), np.zeros(3)).to_bytes()


def test_target_round_trip() -> None:
    t = Target.from_bytes(
        Target(np.array([0.4, -0.3, 0.3]), np.array([0, 0, 0, 2.0]), seq=2, stamp=1.0).to_bytes()
    )
    assert (
        np.allclose(t.position, [0.4, -0.3, 0.3]) and np.allclose(t.orientation, [0, 0, 0, 1]) and t.seq == 2
    )
    t = Target.from_bytes(b'{"schema": 1, "position": [1, 2, 3]}')
    assert t.orientation is None
    for bad, field in ((b'{"schema": 1, "position": [1, 2]}', "target.position"), (b'{"schema": 1}', "target.position"),
                       (b'{"schema": 1, "position": [1, 2, 3], "orientation": [0, 0, 0, 0]}', "orientation")):  # fmt: skip
        with pytest.raises(ProtocolError) as err:
            Target.from_bytes(bad)
        assert err.value.field == field


def test_state_round_trip() -> None:
    s = State(
        time=1.25, status="holding", joint_positions=np.arange(7) * 0.1, ee_position=np.array([0.5, 0.0, 0.4]),
        target=np.array([0.5, -0.3, 0.3]), seq=9, stamp=100.0, detail="no obstacles for 0.6 s", obstacles=("table", "box"),
        obstacle_seq=4, obstacle_frame=2, min_level=1.3, latency_ms=0.4, rejected=3, rejected_by_reason={"parse": 2, "schema": 1},
        last_rejection="obstacles: not JSON",
    )  # fmt: skip
    raw = s.to_bytes()
    back = State.from_bytes(raw)
    assert (
        back.status == "holding"
        and back.obstacles == ("table", "box")
        and back.rejected_by_reason == {"parse": 2, "schema": 1}
    )
    assert (
        np.allclose(back.joint_positions, s.joint_positions)
        and back.min_level == 1.3
        and back.latency_ms == 0.4
    )
    d = json.loads(raw)
    d["min_level"] = None
    assert State.from_bytes(json.dumps(d)).min_level is None
    d["status"] = "flying"
    with pytest.raises(ProtocolError, match="state.status"):
        State.from_bytes(json.dumps(d))
    with pytest.raises(ProtocolError, match="state.status"):
        State(0.0, "flying", np.zeros(7), np.zeros(3), np.zeros(3)).to_bytes()


def test_joint_messages_round_trip_and_lengths() -> None:
    c = JointCommand.from_bytes(
        JointCommand(np.arange(7.0), np.ones(7), time=0.5, seq=3).to_bytes(), n_joints=7
    )
    assert np.allclose(c.positions, np.arange(7.0)) and c.seq == 3 and c.time == 0.5
    s = JointState.from_bytes(JointState(np.zeros(7)).to_bytes(), n_joints=7)
    assert s.velocities is None
    with pytest.raises(ProtocolError, match="expected 7 numbers, got 6") as err:
        JointState.from_bytes(JointState(np.zeros(6)).to_bytes(), n_joints=7)
    assert err.value.field == "joint_state.positions" and err.value.reason == "length"
    with pytest.raises(ProtocolError, match="joint_state.velocities"):
        JointState.from_bytes(b'{"schema": 1, "positions": [0, 0], "velocities": [0]}')


def test_rgbd_round_trip_u16_and_f32() -> None:
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = rng.integers(0, 3000, (48, 64), dtype=np.uint16)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.9]
    m = RGBDMessage(color, depth, 612.9, 613.2, 32.1, 24.2, 1000.0, frame=5, stamp=12.5, T_base_camera=T)
    raw = m.to_bytes()
    assert len(raw) == RGBD_HEADER.size + 48 * 64 * 5 and RGBD_HEADER.size == 200
    assert raw[:4] == b"PPCD"
    back = RGBDMessage.from_bytes(raw)
    assert np.array_equal(back.color, color) and np.array_equal(back.depth, depth)
    assert (back.fx, back.cy, back.frame, back.stamp) == (612.9, 24.2, 5, 12.5)
    assert np.allclose(back.T_base_camera, T)
    assert np.allclose(back.depth_m(), depth / 1000.0)
    f = RGBDMessage.from_bytes(
        RGBDMessage(color, depth.astype(np.float32) / 1000, 600, 600, 32, 24).to_bytes()
    )
    assert f.depth.dtype == np.float32 and f.T_base_camera is None
    assert np.allclose(f.depth_m(), depth / 1000.0)


def test_rgbd_rejections() -> None:
    color = np.zeros((4, 5, 3), np.uint8)
    raw = bytearray(RGBDMessage(color, np.zeros((4, 5), np.uint16), 1, 1, 2, 2).to_bytes())
    cases = {
        "header": bytes(raw[:50]),
        "magic": b"XXXX" + bytes(raw[4:]),
        "version": bytes(raw[:4]) + (9).to_bytes(2, "little") + bytes(raw[6:]),
        "payload": bytes(raw[:-1]),
    }
    for field, payload in cases.items():
        with pytest.raises(ProtocolError) as err:
            RGBDMessage.from_bytes(payload)
        assert err.value.field == field, field
    bad = RGBDMessage(color, np.full((4, 5), np.nan, np.float32), 1, 1, 2, 2).to_bytes()
    with pytest.raises(ProtocolError, match="rgbd.depth"):
        RGBDMessage.from_bytes(bad)
    with pytest.raises(ProtocolError, match="rgbd.depth: expected shape"):
        RGBDMessage(color, np.zeros((5, 4), np.uint16), 1, 1, 2, 2).to_bytes()


def test_decode_cache_reuses_unchanged_and_noisy_obstacles() -> None:
    cache: dict = {}
    first = ObstacleSet.from_bytes(_set().to_bytes(), cache)
    again = ObstacleSet.from_bytes(_set().to_bytes(), cache)
    assert all(a is b for a, b in zip(first.obstacles, again.obstacles))  # unchanged: the same objects
    d = json.loads(_set().to_bytes())
    d["obstacles"][1]["center"][0] += 0.001  # 1 mm of perception noise
    noisy = ObstacleSet.from_bytes(json.dumps(d), cache, tolerance=0.002)
    assert noisy.obstacles[1] is first.obstacles[1]
    exact = ObstacleSet.from_bytes(json.dumps(d), {}, tolerance=0.0)
    assert np.isclose(exact.obstacles[1].shape.center[0], BOX.center[0] + 0.001)
    # the kept obstacle stays the reference: drift accumulates until it exceeds the tolerance
    d["obstacles"][1]["center"][0] += 0.0015
    moved = ObstacleSet.from_bytes(json.dumps(d), cache, tolerance=0.002)
    assert moved.obstacles[1] is not first.obstacles[1]
    assert np.isclose(moved.obstacles[1].shape.center[0], BOX.center[0] + 0.0025)
    # a changed exponent, gain or key set is never noise; a bad value next to a cached one is still rejected
    for key, value in (("m", 3.0), ("gain", 0.5)):
        e = json.loads(json.dumps(d))
        e["obstacles"][1][key] = value
        assert (
            ObstacleSet.from_bytes(json.dumps(e), dict(cache), tolerance=0.002).obstacles[1]
            is not moved.obstacles[1]
        )
    e = json.loads(json.dumps(d))
    e["obstacles"][1]["semi_axes"][0] = -1e-9
    with pytest.raises(ProtocolError, match="semi_axes"):
        ObstacleSet.from_bytes(json.dumps(e), cache, tolerance=0.002)
    assert cache["box"][1] is moved.obstacles[1]  # a rejected set leaves the cache as it was


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rotated=st.booleans())
def test_decode_cache_keeps_exactly_the_obstacles_within_the_tolerance(seed: int, rotated: bool) -> None:
    """The batch decision of the decode cache (every obstacle of a 64-obstacle set at once) against
    the documented rule, obstacle by obstacle: kept (the same object) iff every centre, semi-axis
    and scaled quaternion component moved by less than the tolerance; a value of the wrong type (a
    boolean, a string, null) or out of range refuses the whole set."""
    rng = np.random.default_rng(seed)
    tol, n = 0.002, 64
    wire = []
    for i in range(n):
        o = {"id": f"o{i}", "center": rng.uniform(-1, 1, 3).tolist(), "semi_axes": rng.uniform(0.01, 0.2, 3).tolist(),
             "m": float(rng.choice([1.0, 2.0, 4.0])), "gain": 0.05}  # fmt: skip
        if rotated:
            q = rng.normal(size=4)
            o["rotation"] = (q / np.linalg.norm(q)).tolist()
        wire.append(o)
    cache: dict = {}
    first = ObstacleSet.from_bytes(json.dumps({"schema": 1, "seq": 0, "obstacles": wire}), cache, tol)
    new = json.loads(json.dumps(wire))
    kept, valid = [], True
    for i, o in enumerate(new):
        kind = rng.choice(
            ["same", "noise", "edge", "beyond", "int", "bad"], p=[0.3, 0.3, 0.1, 0.2, 0.05, 0.05]
        )
        key = (["center", "semi_axes"] + (["rotation"] if rotated else []))[rng.integers(3 if rotated else 2)]
        j = int(rng.integers(len(o[key])))
        scale = max(wire[i]["semi_axes"]) if key == "rotation" else 1.0
        if kind == "noise":
            o[key][j] += rng.uniform(-0.9, 0.9) * tol / scale
        elif kind == "edge":  # just beyond the tolerance
            o[key][j] = wire[i][key][j] + tol / scale * 1.0001
        elif kind == "beyond":
            o[key][j] += rng.choice([-1, 1]) * rng.uniform(1.5, 50) * tol / scale
        elif kind == "int":  # an integer where a float was (a semi-axis rounded to 0 is out of range)
            o[key][j] = round(o[key][j])
        elif kind == "bad":
            o[key][j] = [True, "0.1", None, -1.0][
                rng.integers(4 if key == "semi_axes" else 3)
            ]  # (-1: a centre, a quaternion component)
            valid = False
        if kind != "bad":
            valid = valid and min(o["semi_axes"]) >= 1e-3  # (a semi-axis pushed below its range)
            moved = np.abs(np.asarray(o[key], dtype=float) - wire[i][key]) * scale
            kept.append(bool(np.all(moved < tol)))
    payload = json.dumps({"schema": 1, "seq": 1, "obstacles": new})
    if not valid:
        with pytest.raises(ProtocolError):
            ObstacleSet.from_bytes(payload, dict(cache), tol)
        return
    out = ObstacleSet.from_bytes(payload, cache, tol)
    for i, (a, b) in enumerate(zip(out.obstacles, first.obstacles)):
        assert (a is b) == kept[i], (i, new[i], wire[i])
