"""The control loop's schedule, in one process (pipeline.nodes.deadlines): owed periods are stepped
only while they fit in the cycle's budget, never more than MAX_OWED are kept, and a driven arm
(``catch_up=False``) steps one period a cycle whatever it owes."""

from __future__ import annotations

import time

from pipeline.nodes.deadlines import MAX_OWED, STEP_BUDGET, Deadlines


def _at_start(dl: Deadlines) -> None:
    dl.next = time.perf_counter()  # this cycle starts now: its whole budget is left


def test_owed_periods_are_stepped_as_they_fit() -> None:
    dl = Deadlines(0.001, 0.0)
    dl.owe(5)
    dl.stepped(1, 0.25 * STEP_BUDGET * dl.period)  # a step costs a quarter of the budget
    _at_start(dl)
    n = dl.steps_now()
    assert 1 <= n <= 4 and dl.owed == 5 - n
    dl.stepped(1, 10 * dl.period)  # (running mean: now far above the budget)
    for _ in range(40):
        dl.stepped(1, 10 * dl.period)
    _at_start(dl)
    assert dl.steps_now() == 1  # at least one, even when none fits
    dl.owe(10 * MAX_OWED)
    assert dl.owed == MAX_OWED and dl.dropped > 0


def test_a_driven_arm_steps_one_period_a_cycle() -> None:
    dl = Deadlines(0.001, 0.0, catch_up=False)
    dl.owe(4)
    dl.stepped(1, 1e-6)  # cheap steps: catching up would fit
    _at_start(dl)
    assert dl.steps_now() == 1 and dl.owed == 0 and dl.dropped == 3
    fig = dl.figures()
    assert fig["dropped_periods"] == 3 and fig["owed_periods"] == 0
