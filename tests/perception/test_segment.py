"""Segmentation kernels: depth-aware labelling against SciPy's, pixel grouping, the above-table
mask with its flying-pixel filter, the footprint split, and the classification pass that labels
and lists as the separate steps do."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from perception.classify import classify, classify_segments
from perception.footprint import split_footprint
from perception.frames import Intrinsics
from perception.grow import grow
from perception.segment import SegmentConfig, label_grid, object_mask, segment
from perception.workspace import BAND, CANDIDATE, GRAZING, SUPPORT

EIGHT = np.ones((3, 3), dtype=int)


@pytest.mark.parametrize("density", [0.3, 0.55, 0.8])
def test_labels_match_scipy_on_a_flat_depth(density: float) -> None:
    rng = np.random.default_rng(int(density * 10))
    mask = rng.random((120, 160)) < density
    depth = np.ones(mask.shape, dtype=np.float32)
    labels, k = label_grid(mask, depth, 0.01, 0.02)
    ref, k_ref = ndimage.label(mask, structure=EIGHT)  # also numbered in raster order of first pixel
    assert k == k_ref and np.array_equal(labels, ref)


def test_a_depth_step_cuts_a_component_and_groups_are_consistent() -> None:
    mask = np.zeros((40, 60), dtype=bool)
    mask[5:35, 5:55] = True
    depth = np.full(mask.shape, 1.0, dtype=np.float32)
    depth[:, 30:] = 1.2  # 20 cm behind: more than 1 cm + 2 % of the depth
    depth[:, 20] += np.float32(0.025)  # 2.5 cm: within the threshold, stays connected
    segs = segment(mask, depth, SegmentConfig())
    assert len(segs.counts) - 1 == 2 and list(segs.counts[1:]) == [30 * 25, 30 * 25]
    for label in (1, 2):
        pix = segs.pixels(label)
        assert np.all(np.diff(pix) > 0) and np.all(segs.labels.reshape(-1)[pix] == label)
    assert len(segs.order) == mask.sum()


def test_object_mask_keeps_the_height_band_and_drops_edge_on_pixels() -> None:
    h, w = 30, 40
    intr = Intrinsics(w, h, 500.0, 500.0, 19.5, 14.5, 1000.0)
    z = np.full((h, w), 1.0, dtype=np.float32)
    z[:, 20:] = np.linspace(1.0, 3.0, 20, dtype=np.float32)[None, :]  # a surface seen almost edge-on
    z[:, :3] = 3.045  # on the table
    valid = np.ones((h, w), dtype=bool)
    valid[0, 5] = False
    normal, offset = np.array([0.0, 0.0, -1.0]), 3.05  # the camera looks straight down on a table 3.05 m away
    config = SegmentConfig(max_height=3.0)
    mask, grazing = object_mask(z, valid, intr, 1, normal, offset, config)
    assert not mask[:, :3].any() and not mask[0, 5] and mask[1:, 4:19].all()
    assert not mask[:, 3].any()  # beside the 2 m depth edge to the table: edge-on too
    # 10 cm per pixel at 1-3 m: edge-on, from the ramp's first column; the last column has no
    # right neighbour and is kept
    assert not mask[:, 20:39].any() and mask[:, 39].all() and grazing == h * 20  # (and column 3)
    kept, none = object_mask(z, valid, intr, 1, normal, offset, replace(config, max_grazing_tan=0.0))
    assert none == 0 and kept[:, 20:].all()
    high, _ = object_mask(z, valid, intr, 1, normal, offset, SegmentConfig())  # above 1 m: not on the table
    assert not high[:, 4:19].any()


def test_footprint_split_separates_only_what_stands_apart() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 0.05, (500, 3))
    b = rng.uniform(0, 0.05, (400, 3)) + [0.2, 0, 0]
    groups = split_footprint(np.vstack([a, b]).astype(np.float32), 0.01, 50)
    assert set(groups[:500]) == {0} and set(groups[500:]) == {1}
    touching = split_footprint(np.vstack([a, b - [0.15, 0, 0]]).astype(np.float32), 0.01, 50)
    assert np.all(touching == 0)
    crumbs = split_footprint(
        np.vstack([a, b[:10]]).astype(np.float32), 0.01, 50
    )  # too few: joins the largest
    assert np.all(crumbs == 0)


def test_the_classification_pass_labels_and_lists_as_the_separate_steps_do(
    uois_classify_args: tuple[object, ...],
) -> None:
    """classify_segments (labels and lists made while the codes are swept) gives what classify,
    segment over the CANDIDATE mask and the growth finding its pixels in the codes give, on a
    real frame (with a table: BAND pixels; with flying pixels: GRAZING ones)."""
    *args, grazing = uois_classify_args
    z = args[0]
    config = SegmentConfig()
    codes, labelled = classify_segments(*args, grazing, (config.jump_abs, config.jump_rel))
    assert np.array_equal(codes, classify(*args, grazing))
    flat = codes.reshape(-1)
    assert np.array_equal(labelled.grazing, np.flatnonzero(flat == GRAZING)) and len(labelled.grazing) > 0
    assert np.array_equal(labelled.band, np.flatnonzero(flat == BAND)) and len(labelled.band) > 0
    ref = segment(codes == CANDIDATE, z, config)
    got = labelled.segments
    for a, b in (
        (got.labels, ref.labels),
        (got.counts, ref.counts),
        (got.order, ref.order),
        (got.starts, ref.starts),
    ):
        assert np.array_equal(a, b)
    small = got.counts[1:] < config.min_pixels
    codes_a, codes_b = codes.copy(), codes.copy()
    listed = (labelled.grazing, labelled.band)
    grown_a = grow(got, small, codes_a, GRAZING, BAND, SUPPORT, z, listed=listed, label_code=CANDIDATE)
    grown_b = grow(ref, small, codes_b, GRAZING, BAND, SUPPORT, z, label_code=CANDIDATE)
    assert np.array_equal(codes_a, codes_b)
    (sa, left_a, at_a), (sb, left_b, at_b) = grown_a, grown_b
    assert np.array_equal(sa.labels, sb.labels) and np.array_equal(sa.order, sb.order)
    assert (
        np.array_equal(sa.counts, sb.counts) and np.array_equal(left_a, left_b) and np.array_equal(at_a, at_b)
    )
    assert sa.counts.sum() > got.counts[1:][~small].sum()  # it grew over loose and band pixels
    # the band pixels left BAND are those a component took, the others became SUPPORT
    assert (sa.labels[codes_a == BAND] > 0).all()
