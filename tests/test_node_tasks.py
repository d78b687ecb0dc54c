"""The firmware's slow-task table: rates, switching off, overrun counting."""

from __future__ import annotations

import pytest

from firmware_sim.node.tasks import Task, TaskTable


def test_tasks_run_at_their_rates_and_skip_ahead_when_late():
    runs: list[tuple[str, float]] = []
    table = TaskTable([
        Task("fast", 0.1, lambda now: runs.append(("fast", now))),
        Task("slow", 1.0, lambda now: runs.append(("slow", now))),
    ])
    for step in range(21):  # 0 .. 2 s in 0.1 s steps, simulated
        table.run_due(step * 0.1 + 1e-9)
    assert sum(1 for n, _ in runs if n == "fast") == 21
    assert [round(t, 6) for n, t in runs if n == "slow"] == [0.0, 1.0, 2.0]
    # late by 5 periods: one run, then back on the period grid (no burst of catch-up runs)
    runs.clear()
    table.run_due(2.6 + 1e-9)
    table.run_due(2.6 + 1e-9)
    assert [n for n, _ in runs] == ["fast"]
    assert table["fast"].next_due == pytest.approx(2.7)


def test_a_task_switched_off_does_not_run_and_a_new_period_starts_now():
    runs = []
    table = TaskTable([Task("hb", 1.0, runs.append)])
    table.run_due(0.0)
    table.set_period("hb", None)
    table.run_due(5.0)
    assert runs == [0.0]
    table.set_period("hb", 0.5)
    table.run_due(5.1)
    assert runs == [0.0, 5.1]
    assert table["hb"].rate_hz == 2.0


def test_overruns_are_counted_against_the_budget():
    # budgets no run can meet (negative) and none can miss: the count, not the clock
    table = TaskTable([
        Task("tight", 0.1, lambda now: None, budget_us=-1.0),
        Task("loose", 0.1, lambda now: None, budget_us=1e9),
    ])
    for step in range(3):
        table.run_due(step * 0.1)
    rep = {r["name"]: r for r in table.report()}
    assert rep["tight"]["runs"] == 3 and rep["tight"]["overruns"] == 3
    assert rep["loose"]["runs"] == 3 and rep["loose"]["overruns"] == 0


def test_task_names_are_unique():
    with pytest.raises(ValueError, match="unique"):
        TaskTable([Task("a", 1.0, print), Task("a", 2.0, print)])
