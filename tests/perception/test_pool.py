"""The objects of a frame fitted on several threads (perception.pool, perception.fit_frame):
the same obstacles, bit for bit and in the same order, whatever the worker count; the count
configurable and range-checked."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from perception import pool
from perception.errors import ConfigError
from perception.fit import FitConfig, box_shapes, fit_box
from perception.frames import open_dataset
from perception.perceive import PerceptionConfig, PerceptionResult, perceive_frame, verify_coverage
from perception.pool import WORKERS_ENV, default_workers, run_ordered

UOIS = Path(__file__).resolve().parents[2] / "data" / "datasets" / "uois-tabletop"


def _flat(result: PerceptionResult) -> list[object]:
    out: list[object] = []
    for o in result.obstacles:
        s = o.shape
        out.append((o.id, o.object_id, o.part, o.points, o.standing, s.exponent, sorted(o.stats.items())))
        out.append(np.concatenate([s.center, s.semi_axes, np.asarray(s.rotation).ravel()]).tobytes())
    return out


def test_run_ordered_keeps_the_order_and_uses_the_pool(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pool, "PARALLEL_POINTS", 0)
    seen: set[int] = set()

    def work(x: int) -> int:
        seen.add(threading.get_ident())
        time.sleep(0.002)  # long enough that the calling thread takes items too
        return x * x

    side_ran: list[bool] = []
    items = list(range(40))
    out = run_ordered(work, items, [(7 * i) % 11 for i in items], 2, lambda: side_ran.append(True))
    assert out == [x * x for x in items] and side_ran == [True]
    assert threading.get_ident() in seen  # the calling thread takes items too
    # serial below the threshold, and with one worker
    monkeypatch.setattr(pool, "PARALLEL_POINTS", 10**9)
    assert run_ordered(work, items, [1] * len(items), 2, lambda: None) == [x * x for x in items]
    assert run_ordered(work, items, [1] * len(items), 1, lambda: None) == [x * x for x in items]


def test_run_ordered_raises_a_workers_exception(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pool, "PARALLEL_POINTS", 0)

    def work(x: int) -> int:
        if x == 5:
            raise ValueError("bad item")
        return x

    with pytest.raises(ValueError, match="bad item"):
        run_ordered(work, list(range(12)), [1] * 12, 2, lambda: None)


def test_worker_count_config_and_env(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match="workers"):
        PerceptionConfig(workers=-1)
    monkeypatch.setenv(WORKERS_ENV, "1")
    assert default_workers(0) == 1 and default_workers(3) == 3
    monkeypatch.setenv(WORKERS_ENV, "zero")
    with pytest.raises(ConfigError, match=WORKERS_ENV):
        default_workers(0)
    monkeypatch.delenv(WORKERS_ENV)
    assert default_workers(0) >= 1


def test_box_shapes_are_fit_box() -> None:
    rng = np.random.default_rng(0)
    lo = rng.normal(size=(9, 3))
    hi = lo + np.abs(rng.normal(size=(9, 3))) * 0.05
    config = FitConfig()
    centres, axes, m, scale = box_shapes(lo, hi, config)
    for i in range(9):
        part = fit_box(lo[i], hi[i], 3, config)
        assert part.shape.center.tobytes() == centres[i].tobytes()
        assert part.shape.semi_axes.tobytes() == axes[i].tobytes()
        assert part.shape.exponent == m and part.scale == scale


def test_the_frame_is_the_same_on_one_or_two_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every obstacle (centre, axes, m, rotation, ids, stats) the same bit for bit, in the same
    order, fitted serially or on two threads (the threshold off: every frame in parallel)."""
    monkeypatch.setattr(pool, "PARALLEL_POINTS", 0)
    for frame in list(open_dataset(UOIS).frames())[:3]:
        one = perceive_frame(frame, PerceptionConfig(workers=1))
        two = perceive_frame(frame, PerceptionConfig(workers=2))
        assert _flat(one) == _flat(two)
        assert verify_coverage(two).coverage == 1.0
