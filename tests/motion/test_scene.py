import pytest

from motion.scenes.scene import SceneError, load_scene, parse_scene, save_scene

GOOD = {
    "name": "s",
    "space": "task",
    "start": [0.0, 0.0, 0.0],
    "target": [1.0, 0.0, 0.0],
    "obstacles": [{"id": "a", "center": [0.5, 0.3, 0.0], "semi_axes": [0.1, 0.1, 0.1]}],
}


def with_(path, value):
    import copy

    d = copy.deepcopy(GOOD)
    *head, last = path
    node = d
    for key in head:
        node = node[key]
    node[last] = value
    return d


def test_defaults_are_filled():
    s = parse_scene(GOOD)
    assert (s.dt, s.duration, s.tolerance, s.dynamics.alpha, s.dynamics.beta) == (
        0.001,
        120.0,
        0.005,
        8.5,
        1.0,
    )
    o = s.obstacles[0]
    assert (o.obstacle.gain, o.obstacle.eta, o.obstacle.shape.exponent, o.appear_at, o.vanish_at) == (
        0.02,
        0.1,
        1.0,
        0.0,
        None,
    )


@pytest.mark.parametrize(
    "data, message",
    [
        (with_(["colour"], 1), "scene.json: colour: unknown field"),
        (with_(["space"], "cartesian"), "space: expected 'task' or 'joint'"),
        (with_(["start"], [0, 0]), "scene.json: start: expected 3 numbers, got 2"),
        (
            with_(["target"], [0, float("nan"), 0]),
            r"scene.json: target\[1\]: expected a finite number, got nan",
        ),
        (
            with_(["obstacles", 0, "semi_axes"], [0.1, -0.1, 0.1]),
            r"obstacle 'a': semi_axes\[1\]: expected a number > 0, got -0.1",
        ),
        (with_(["obstacles", 0, "center"], [0.5, 0.3]), "obstacle 'a': center: expected 3 numbers, got 2"),
        (with_(["obstacles", 0, "m"], 0.5), "obstacle 'a': m: expected a number >= 1, got 0.5"),
        (with_(["obstacles", 0, "radius"], 0.5), r"obstacles\[0\]: radius: unknown field"),
        (with_(["obstacles", 0, "center"], [0.0, 0.0, 0.0]), "start .* is inside or on obstacle 'a'"),
        (with_(["obstacles", 0, "center"], [1.0, 0.05, 0.0]), "target .* is inside or on obstacle 'a'"),
        (with_(["dynamics"], {"alpha": 8.5, "gamma": 1}), "dynamics: gamma: unknown field"),
        (with_(["dt"], 0), "dt: expected a number > 0, got 0"),
    ],
)
def test_bad_scenes_are_rejected_with_a_message_naming_the_field(data, message):
    with pytest.raises(SceneError, match=message):
        parse_scene(data, "scene.json")


def test_round_trip_through_a_file(tmp_path):
    data = with_(["target_changes"], [{"at": 2.0, "target": [0.0, 1.0, 0.0]}])
    s = parse_scene(data)
    save_scene(s, tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json")
    assert back.target_changes[0][0] == 2.0 and back.final_target.tolist() == [0.0, 1.0, 0.0]


def test_unreadable_and_invalid_json_name_the_file(tmp_path):
    with pytest.raises(SceneError, match="missing.json: cannot read"):
        load_scene(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SceneError, match="bad.json: not valid JSON"):
        load_scene(tmp_path / "bad.json")


def test_all_bundled_scenes_load():
    from pathlib import Path

    files = sorted(Path(__file__).resolve().parents[2].joinpath("data", "scenes").glob("*.json"))
    assert len(files) >= 6
    for f in files:
        if not f.name.endswith(".obstacles.json"):
            load_scene(f)
