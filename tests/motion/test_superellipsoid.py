import numpy as np
import pytest

from motion.superellipsoid import ShapeError, Superellipsoid, matrix_to_quaternion, quaternion_to_matrix


def random_shape(rng, m):
    q = rng.normal(size=4)
    return Superellipsoid.from_quaternion(rng.normal(size=3), rng.uniform(0.05, 0.5, 3), m, q)


@pytest.mark.parametrize("m", [1.0, 1.5, 2.0, 3.0])
def test_surface_mesh_lies_on_the_surface(m):
    shape = random_shape(np.random.default_rng(1), m)
    vertices, faces = shape.surface_mesh(12)
    assert np.allclose(shape.level(vertices), 1.0, atol=1e-9)
    assert faces.max() < len(vertices)


def test_level_is_homogeneous_and_normal_satisfies_euler_identity():
    rng = np.random.default_rng(2)
    shape = random_shape(rng, 2.0)
    p = rng.normal(size=(50, 3))
    offset = p - shape.center
    assert np.allclose(shape.level(shape.center + 3.0 * offset), 3.0 * shape.level(p))
    assert np.allclose(np.einsum("ij,ij->i", offset, shape.normal(p)), shape.value(p))
    # normal = (1/2m) grad h, checked by finite differences
    eps = 1e-6
    grad = np.stack(
        [(shape.value(p + eps * e) - shape.value(p - eps * e)) / (2 * eps) for e in np.eye(3)], -1
    )
    assert np.allclose(shape.normal(p), grad / (2 * shape.exponent), rtol=1e-5, atol=1e-6)


def test_contains_and_volume():
    sphere = Superellipsoid([0, 0, 0], [2, 2, 2])
    assert sphere.contains([[0, 0, 1.9], [0, 0, 2.1]]).tolist() == [True, False]
    assert sphere.volume() == pytest.approx(4 / 3 * np.pi * 8)
    box_like = Superellipsoid([0, 0, 0], [1, 1, 1], 20.0)  # EXPONENT_MAX: the boxiest valid shape
    assert box_like.volume() == pytest.approx(8.0, rel=0.05)


def test_far_points_do_not_overflow():
    shape = Superellipsoid([0, 0, 0], [0.01, 0.01, 0.01], 3.0)
    assert np.isfinite(shape.level([1e6, 0, 0]))


def test_dict_round_trip_and_quaternion_round_trip():
    rng = np.random.default_rng(3)
    shape = random_shape(rng, 1.5)
    back = Superellipsoid.from_dict(shape.to_dict())
    assert np.allclose(back.rotation, shape.rotation) and np.allclose(back.center, shape.center)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    assert np.allclose(np.abs(matrix_to_quaternion(quaternion_to_matrix(q))), np.abs(q))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(center=[0, 0], semi_axes=[1, 1, 1]), "semi_axes: expected 2 numbers"),
        (dict(center=[0, 0, 0], semi_axes=[1, 0, 1]), r"semi_axes\[1\]: expected a number >= 0.001"),
        (dict(center=[0, np.nan, 0], semi_axes=[1, 1, 1]), r"center\[1\]: expected a finite number, got nan"),
        (dict(center=[0, 0, 0], semi_axes=[1, 1, 1], exponent=0.5), "m: "),
        (dict(center=[0, 0], semi_axes=[1, 1], rotation=[[1, 1], [0, 1]]), "orthonormal"),
    ],
)
def test_malformed_shapes_are_rejected(kwargs, message):
    with pytest.raises(ShapeError, match=message):
        Superellipsoid(**kwargs)


def test_batched_levels_match_each_shape():
    from motion.superellipsoid import levels

    rng = np.random.default_rng(4)
    shapes = [random_shape(rng, m) for m in (1.0, 2.0, 3.0, 1.5)]
    p = rng.normal(size=(40, 3))
    assert np.allclose(levels(shapes, p), np.stack([s.level(p) for s in shapes]))


def test_trusted_constructor_gives_the_same_shape():
    shape = random_shape(np.random.default_rng(5), 2.0)
    fast = Superellipsoid.trusted(shape.center, shape.semi_axes, shape.exponent, shape.rotation)
    p = np.random.default_rng(6).normal(size=(10, 3))
    assert np.allclose(fast.level(p), shape.level(p)) and fast.to_dict() == shape.to_dict()


def test_scaled_multiplies_the_axes_and_refuses_a_bad_factor() -> None:
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shape = Superellipsoid([0.1, 0.2, 0.3], [0.05, 0.04, 0.03], 4.0, R)
    big = shape.scaled(1.5)
    assert np.array_equal(big.semi_axes, shape.semi_axes * 1.5)
    assert np.array_equal(big.center, shape.center) and np.array_equal(big.rotation, shape.rotation)
    assert big.exponent == shape.exponent and not big.semi_axes.flags.writeable
    p = np.array([[0.13, 0.21, 0.31]])
    assert big.level(p)[0] == pytest.approx(shape.level(p)[0] / 1.5)  # level is homogeneous
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ShapeError, match="scaled"):
            shape.scaled(bad)
