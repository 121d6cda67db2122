"""Flying pixels (perception.flying): set apart from the fit, covered after it, and the gaps between
neighbours they no longer close; a loose pixel joins the neighbour nearest in depth, and nothing
joins an object through a flying pixel (perception.grow)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motion.superellipsoid import Superellipsoid, levels
from perception.clusters import Cluster, cube_boxes
from perception.errors import ConfigError
from perception.flying import MAX_GROW, gather, grow_to_take, set_apart
from perception.grow import grow
from perception.perceive import PerceptionConfig, perceive_frame, verify_coverage
from perception.scene_kinds import crowded_scene, make, score
from perception.segment import SegmentConfig, segment
from perception.workspace import BAND, CANDIDATE, GRAZING, SUPPORT


def _two_faces() -> tuple[np.ndarray, np.ndarray]:
    """A 12 x 12 depth grid (m): a face at 0.70 m (columns 0-5), another at 0.76 m (columns 7-11),
    column 6 empty but for one pixel between them."""
    z = np.zeros((12, 12), dtype=np.float32)
    z[:, :6] = 0.70
    z[:, 7:] = 0.76
    return z, z > 0


def test_a_mix_of_two_surfaces_is_set_apart_and_a_surface_is_not() -> None:
    z, _ = _two_faces()
    z[5, 6] = 0.73  # a mixed pixel: 3 cm off both faces
    z[8, 6] = 0.702  # on the near face's edge (2 mm)
    valid = z > 0
    pixels = np.array([5 * 12 + 5, 5 * 12 + 6, 8 * 12 + 6, 3 * 12 + 9], dtype=np.intp)
    points = np.arange(12, dtype=np.float32).reshape(4, 3)  # carried along with their pixels
    c = Cluster(pixels, points, np.zeros(3), True)
    kept_pixels, kept_points, apart = set_apart(c, 1, z, valid, 0.005)
    assert apart.pixels.tolist() == [5 * 12 + 6] and apart.owner.tolist() == [1]
    assert np.array_equal(apart.points, points[[1]])
    assert kept_pixels.tolist() == [5 * 12 + 5, 8 * 12 + 6, 3 * 12 + 9]
    assert np.array_equal(kept_points, points[[0, 2, 3]])
    assert c.pixels is pixels  # the cluster itself is not changed
    # off: nothing apart; every pixel apart (a cluster of nothing but mixes): they are its shape
    assert len(set_apart(c, 1, z, valid, 0.0)[2].pixels) == 0
    alone = Cluster(pixels[1:2], points[1:2], np.zeros(3), True)
    assert len(set_apart(alone, 1, z, valid, 0.005)[2].pixels) == 0
    both = gather([apart, set_apart(c, 2, z, valid, 0.0)[2], set_apart(c, 3, z, valid, 0.005)[2]])
    assert both.owner.tolist() == [1, 3] and both.pixels.tolist() == [66, 66]


def test_a_loose_pixel_joins_the_neighbour_nearest_in_depth() -> None:
    """A can's side seen edge-on borders the can and the top of a box 6 cm nearer: it is the can's,
    although the box comes first in raster order."""
    z, _ = _two_faces()
    z[5, 6] = 0.757
    codes = np.full(z.shape, CANDIDATE, dtype=np.uint8)
    codes[:, 6] = 0
    codes[5, 6] = GRAZING
    segs = segment(codes == CANDIDATE, z, SegmentConfig())
    box, can = segs.labels[5, 5], segs.labels[5, 7]
    assert box != can and box > 0 and can > 0
    small = np.zeros(len(segs.counts) - 1, dtype=bool)
    grown, _, _ = grow(segs, small, codes, GRAZING, BAND, SUPPORT, z, label_code=CANDIDATE)
    assert grown.labels[5, 6] == can


def test_a_flying_pixel_labelled_with_an_object_joins_nothing_to_it() -> None:
    """A mixed pixel 2 cm off a box's face is labelled with the box (within the labelling's jump);
    a piece of the can 7 cm behind it (a small component: loose) is within the growth's jump of
    it, not of the box. The flying pixel has no neighbour within 5 mm in depth: the piece is not
    joined through it (it is left, for the noise step to give to the nearest object, the can);
    without the rule it joins the box, whose obstacle then spans the gap."""
    z = np.zeros((12, 12), dtype=np.float32)
    z[:, :6] = 0.70
    z[5, 6] = 0.72  # the flying pixel, labelled with the box
    z[5, 7] = 0.79  # the piece of the can
    codes = np.zeros(z.shape, dtype=np.uint8)
    codes[z > 0] = CANDIDATE
    segs = segment(codes == CANDIDATE, z, SegmentConfig(min_pixels=1))
    box, piece = segs.labels[5, 5], segs.labels[5, 7]
    assert segs.labels[5, 6] == box and piece not in (0, box)
    small = np.arange(1, len(segs.counts)) == piece  # the piece is a noise candidate: loose
    args = (segs, small, codes, GRAZING, BAND, SUPPORT, z)
    kept, left, _ = grow(*args, label_code=CANDIDATE, lonely=0.005)
    assert kept.labels[5, 7] == 0 and left[5, 7]
    segs = segment(codes == CANDIDATE, z, SegmentConfig(min_pixels=1))
    joined, _, _ = grow(segs, small, codes, GRAZING, BAND, SUPPORT, z, label_code=CANDIDATE)
    assert joined.labels[5, 7] == box


def test_the_growth_goes_through_a_flying_pixel_to_nothing_beyond() -> None:
    """Loose pixels in a row from a face: one on the face's edge (2 mm) carries the growth on; a
    mixed one (no neighbour within 5 mm) is joined, and the loose pixel beyond it is not."""
    z = np.zeros((12, 12), dtype=np.float32)
    z[:, :6] = 0.70
    z[5, 6], z[5, 7], z[5, 8] = 0.702, 0.73, 0.76  # edge, mixed, beyond (each 3 cm from the next)
    z[2, 6], z[2, 7] = 0.702, 0.704  # a surface's edge: both carry on
    codes = np.zeros(z.shape, dtype=np.uint8)
    codes[:, :6] = CANDIDATE
    codes[(z > 0) & (codes == 0)] = GRAZING
    segs = segment(codes == CANDIDATE, z, SegmentConfig())
    small = np.zeros(len(segs.counts) - 1, dtype=bool)
    grown, left, _ = grow(segs, small, codes, GRAZING, BAND, SUPPORT, z, label_code=CANDIDATE, lonely=0.005)
    box = grown.labels[5, 5]
    assert grown.labels[5, 6] == box and grown.labels[5, 7] == box and grown.labels[5, 8] == 0 and left[5, 8]
    assert grown.labels[2, 6] == box and grown.labels[2, 7] == box
    segs = segment(codes == CANDIDATE, z, SegmentConfig())
    through, _, _ = grow(segs, small, codes, GRAZING, BAND, SUPPORT, z, label_code=CANDIDATE)
    assert through.labels[5, 8] == box  # without the rule: the growth goes on through it


@pytest.mark.parametrize("seed", range(20))
def test_a_growth_takes_only_what_it_holds_and_keeps_what_was_inside(seed: int) -> None:
    """grow_to_take over random shapes and points: a taken point ends inside its part with the
    margin, every point inside a part before stays inside, no part grows by more than the cap on
    its largest semi-axis, and a point that may grow nothing (owner 0) is never taken."""
    rng = np.random.default_rng(seed)
    shapes = []
    for _ in range(int(rng.integers(1, 6))):
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        shapes.append(
            Superellipsoid(
                rng.uniform(-0.2, 0.2, 3), rng.uniform(0.005, 0.15, 3), float(rng.choice([1, 2, 4, 8])), R
            )
        )
    owner_of = rng.integers(1, 4, len(shapes)).astype(np.int64)
    pts = rng.uniform(-0.4, 0.4, (200, 3))
    wants = rng.integers(0, 4, len(pts)).astype(np.int64)
    margin = float(rng.uniform(0.0, 0.1))
    before = levels(shapes, pts)
    take, factor, lev = grow_to_take(shapes, owner_of, pts, wants, margin, MAX_GROW)
    assert np.array_equal(lev, before) and factor.min() >= 1.0
    grown = [
        Superellipsoid(sh.center, sh.semi_axes * g, sh.exponent, sh.rotation) for sh, g in zip(shapes, factor)
    ]
    after = levels(grown, pts)
    assert np.all(after[before <= 1.0] <= 1.0 + 1e-12)  # nothing held is lost
    mine = owner_of[:, None] == wants[None, :]
    held = np.where(mine, after, np.inf).min(axis=0)
    assert np.all(held[take] * (1.0 + margin) <= 1.0 + 1e-9)
    assert not take[wants == 0].any()
    for sh, g in zip(shapes, factor):
        assert (g - 1.0) * sh.semi_axes.max() <= MAX_GROW + 1e-12


def test_boxes_coarsen_until_they_fit_the_budget() -> None:
    """200 scattered points: one box per occupied 1.5 cm cube while they fit the limit; over it the
    cube doubles (up to the coarsest) so that the boxes hold every point, not the fullest only."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.0, 0.2, (200, 3)).astype(np.float32)
    pix = np.arange(200, dtype=np.intp)
    fine = cube_boxes(pix, pts, 0.015, 1000)
    assert sum(len(c.pixels) for c in fine) == 200 and len(fine) > 48
    capped = cube_boxes(pix, pts, 0.015, 48)  # no coarser cube allowed: the 48 fullest
    assert len(capped) == 48 and sum(len(c.pixels) for c in capped) < 200
    coarse = cube_boxes(pix, pts, 0.015, 48, 0.12)
    assert len(coarse) <= 48 and sorted(np.concatenate([c.pixels for c in coarse]).tolist()) == list(
        range(200)
    )
    for c in coarse:  # each box holds its points and spans at most one cube
        assert c.box is not None
        lo, hi = c.box
        assert np.all(c.points >= lo - 1e-7) and np.all(c.points <= hi + 1e-7)
        assert np.all(hi - lo <= 0.12 + 1e-6)


def test_flying_pixels_no_longer_close_the_gaps() -> None:
    """With the sensor model's flying pixels, the 2 cm gaps of every crowded kind: obstacle volume
    in their middle centimetre at most 25 cm^3 of 120 per frame and at most 60 % of what the fit
    gives when every flying pixel shapes its part (measured: 4.7 / 9.8 / 20.3 / 11.1 against
    25.4 / 47.7 / 64.5 / 48.8 cm^3, crowded / 1280x720 / top-down / rolled), a free slot of at
    least 2 mm through every gap (0 mm for every can-box gap before flying pixels were set apart); the
    contract still holds and every object keeps 99.5 % of its points inside."""
    off = replace(PerceptionConfig(), flying_apart=0.0)
    for kind in ("crowded", "crowded_hd", "top_down", "rolled"):
        r = make(kind)
        res = perceive_frame(r.frame)
        sc = score(res, r, crowded_scene()[1])
        before = score(perceive_frame(r.frame, off), r, crowded_scene()[1])
        assert sc["gap_volume"] <= min(25e-6, 0.6 * before["gap_volume"]), (kind, sc["gap_volume"])
        assert min(sc["gap_free"]) >= 0.002 and not sc["merged"], (kind, sc["gap_free"])
        assert sc["min_inside"] >= 0.995, (kind, sc["objects"])
        cov = verify_coverage(res)  # every point the contract requires is inside, re-tested
        assert cov.coverage == 1.0 and cov.noise == res.coverage.noise


@pytest.mark.parametrize("kind", ["crowded", "crowded_hd", "top_down", "rolled"])
def test_every_gap_stays_open_over_sensor_seeds(kind: str) -> None:
    """Nine more draws of the sensor model (seeds 1-9) of each crowded kind: a free slot of at least
    2 mm through every 2 cm gap (measured >= 3.5 mm over seeds 0-9; 150 of these 160 gaps, 36 of
    the 40 can-box ones, before a flying pixel stopped joining pieces to its object, parts faced
    the widest gap and a flying pixel grew its part by at most 1.5 mm), no pair merged, every
    object >= 99.5 % inside, the contract verified."""
    for seed in range(1, 10):
        r = make(kind, seed=seed)
        res = perceive_frame(r.frame)
        sc = score(res, r, crowded_scene()[1])
        assert min(sc["gap_free"]) >= 0.002 and not sc["merged"], (kind, seed, sc["gap_free"])
        assert sc["min_inside"] >= 0.995, (kind, seed, sc["objects"])
        cov = verify_coverage(res)
        assert cov.coverage == 1.0 and cov.noise == res.coverage.noise


def test_the_frame_is_perceived_the_same_on_any_number_of_workers() -> None:
    r = make("crowded_hd")
    a, b = (perceive_frame(r.frame, replace(PerceptionConfig(), workers=w)) for w in (1, 2))
    assert len(a.objects) == len(b.objects) and len(a.noise) == len(b.noise)
    for x, y in zip(a.objects + a.noise, b.objects + b.noise):
        assert np.array_equal(x.shape.center, y.shape.center)
        assert np.array_equal(x.shape.semi_axes, y.shape.semi_axes)


@pytest.mark.parametrize("bad", [-0.001, 0.06, float("nan")])
def test_the_flying_distance_is_range_checked(bad: float) -> None:
    with pytest.raises(ConfigError, match="flying_apart"):
        PerceptionConfig(flying_apart=bad)
