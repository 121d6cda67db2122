"""The classification runs its rows on every numba thread (perception.cloud: Threads): its codes
must not depend on the thread count, bit for bit, and several threads may call it at once."""

from __future__ import annotations

import threading

import numba
import numpy as np
import pytest

from perception import workspace
from perception.workspace import SUPPORT, classify


def test_the_classification_does_not_depend_on_the_thread_count(
    monkeypatch: pytest.MonkeyPatch, uois_classify_args: tuple[object, ...]
) -> None:
    args = uois_classify_args
    ref = classify(*args)  # type: ignore[arg-type]  # 640x480: the serial kernel
    assert len(np.unique(ref)) >= 4 and (ref == SUPPORT).any()
    monkeypatch.setattr(workspace, "PARALLEL_PIXELS", 0)  # every grid on the parallel kernel
    before = numba.get_num_threads()
    try:
        for n in range(1, numba.config.NUMBA_NUM_THREADS + 1):  # type: ignore[attr-defined]
            numba.set_num_threads(n)
            assert np.array_equal(classify(*args), ref)  # type: ignore[arg-type]
    finally:
        numba.set_num_threads(before)


def test_the_classification_may_be_called_from_several_threads(
    monkeypatch: pytest.MonkeyPatch, uois_classify_args: tuple[object, ...]
) -> None:
    """numba's workqueue layer must not be entered twice at once: classify holds a lock."""
    args = uois_classify_args
    ref = classify(*args)  # type: ignore[arg-type]
    monkeypatch.setattr(workspace, "PARALLEL_PIXELS", 0)
    errors: list[BaseException] = []

    def work() -> None:
        try:
            for _ in range(10):
                assert np.array_equal(classify(*args), ref)  # type: ignore[arg-type]
        except BaseException as exc:  # reported by the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
