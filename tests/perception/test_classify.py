"""The classification and the labelling on the way (perception.classify) cut into blocks of rows
on several threads: the codes, the components (labels, counts, pixel order) and the lists must
not depend on the number of blocks or threads, bit for bit, and must be those of one raster pass
(``perception.segment.segment``); several callers may run it at once."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception import classify as classify_module
from perception.classify import classify, classify_segments
from perception.cloud import rays, valid_mask
from perception.frames import Intrinsics
from perception.segment import SegmentConfig, segment
from perception.workspace import BAND, CANDIDATE, GRAZING, SUPPORT, Workspace

JUMP = (SegmentConfig().jump_abs, SegmentConfig().jump_rel)


def _same(a, b) -> None:
    (ca, la), (cb, lb) = a, b
    assert np.array_equal(ca, cb)
    for x, y in zip(
        (la.segments.labels, la.segments.counts, la.segments.order, la.segments.starts, la.grazing, la.band),
        (lb.segments.labels, lb.segments.counts, lb.segments.order, lb.segments.starts, lb.grazing, lb.band),
    ):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def _against_one_pass(codes, labelled, z) -> None:
    """The labels are those of one raster pass over the CANDIDATE mask; the lists are the GRAZING
    and BAND pixels in raster order."""
    ref = segment(codes == CANDIDATE, z, SegmentConfig())
    for x, y in zip(
        (
            labelled.segments.labels,
            labelled.segments.counts,
            labelled.segments.order,
            labelled.segments.starts,
        ),
        (ref.labels, ref.counts, ref.order, ref.starts),
    ):
        assert np.array_equal(x, y)
    flat = codes.reshape(-1)
    assert np.array_equal(labelled.grazing, np.flatnonzero(flat == GRAZING))
    assert np.array_equal(labelled.band, np.flatnonzero(flat == BAND))


@pytest.mark.parametrize("workers, per_worker", [(1, 1), (2, 1), (2, 2), (3, 3), (7, 5)])
def test_blocks_and_threads_change_nothing(
    monkeypatch: pytest.MonkeyPatch, uois_classify_args: tuple[object, ...], workers: int, per_worker: int
) -> None:
    args = uois_classify_args
    ref = classify_segments(*args, JUMP, 1)  # type: ignore[arg-type]  # one block, this thread
    assert len(np.unique(ref[0])) >= 4 and (ref[0] == SUPPORT).any() and len(ref[1].segments.counts) > 5
    _against_one_pass(ref[0], ref[1], args[0])
    monkeypatch.setattr(classify_module, "PARALLEL_PIXELS", 0)
    monkeypatch.setattr(classify_module, "BLOCKS_PER_WORKER", per_worker)
    _same(classify_segments(*args, JUMP, workers), ref)  # type: ignore[arg-type]
    assert np.array_equal(classify(*args, workers), ref[0])  # type: ignore[arg-type]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(2, 40),
    w=st.integers(1, 40),
    blocks=st.integers(2, 12),
    dropout=st.floats(0.0, 0.6),
    steps=st.floats(0.0, 0.2),
)
def test_any_grid_any_blocks_one_raster_pass(seed, h, w, blocks, dropout, steps) -> None:
    """Random depths (piecewise, with jumps and holes) over a camera looking at everything: each
    block count gives the components and lists of one raster pass."""
    rng = np.random.default_rng(seed)
    z = (
        0.5 + np.cumsum(rng.choice([0.0, steps], size=(h, w)), axis=1) + rng.normal(0, 0.003, (h, w))
    ).astype(np.float32)
    z[rng.random((h, w)) < dropout] = 0.0
    intr = Intrinsics(w, h, 50.0, 50.0, (w - 1) / 2, (h - 1) / 2)
    fu, fv = rays(intr)
    valid = valid_mask(z, 0.1, 5.0)
    grazing = (2.0 / intr.fx, 2.0 / intr.fy, 6.0)
    args = (z, valid, fu, fv, np.eye(4), Workspace.everything(), None, 0.012, 0.03, grazing)
    ref = classify_segments(*args, JUMP, 1)
    _against_one_pass(ref[0], ref[1], z)
    old = classify_module.PARALLEL_PIXELS, classify_module.BLOCKS_PER_WORKER
    try:
        classify_module.PARALLEL_PIXELS, classify_module.BLOCKS_PER_WORKER = 0, blocks
        _same(classify_segments(*args, JUMP, 2 + blocks % 3), ref)
    finally:
        classify_module.PARALLEL_PIXELS, classify_module.BLOCKS_PER_WORKER = old


def test_several_callers_at_once(
    monkeypatch: pytest.MonkeyPatch, uois_classify_args: tuple[object, ...]
) -> None:
    args = uois_classify_args
    ref = classify_segments(*args, JUMP, 1)  # type: ignore[arg-type]
    monkeypatch.setattr(classify_module, "PARALLEL_PIXELS", 0)
    errors: list[BaseException] = []

    def work() -> None:
        try:
            for _ in range(10):
                _same(classify_segments(*args, JUMP, 2), ref)  # type: ignore[arg-type]
        except BaseException as exc:  # reported by the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
