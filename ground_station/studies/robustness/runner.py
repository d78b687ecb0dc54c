"""The matrix over the link: the runs spread over every connected firmware."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from ground_station.errors import GcsError, LinkError
from ground_station.studies.robustness.analysis import RunResult, analyse_run, failed_run
from ground_station.studies.robustness.config import RunSpec

__all__ = ["VehicleLike", "run_matrix"]


class VehicleLike(Protocol):
    """What the runner needs of a ``ground_station.link.Vehicle``."""

    sysid: int

    def param_get(self, name: str) -> float: ...

    def param_set(self, name: str, value: float) -> float: ...

    def run_experiment(self, profile: int, amplitude: float, duration: float,
                       esyn_pct: float = 0.0, seed: int = 0, **kw: Any) -> int: ...

    def fetch_record(self, record_id: int) -> Any: ...

    def abort(self) -> None: ...


def run_matrix(
    vehicles: Sequence[VehicleLike],
    specs: Sequence[RunSpec],
    *,
    on_progress: Callable[[RunSpec, float], None] | None = None,
    on_done: Callable[[RunResult], None] | None = None,
    notes: list[str] | None = None,
) -> list[RunResult]:
    """Run the matrix over the vehicles, one thread per vehicle.

    Each thread takes the next spec from a shared queue, so faster vehicles do
    more runs. A run the firmware refuses or aborts (a :class:`GcsError`) becomes a
    failed :class:`RunResult` with the reason. A vehicle that stops answering (a
    :class:`LinkError`) is dropped: its run goes back to the queue for the others,
    or, when it was the last one, that run and every run not yet made fail with
    the reason. Any other exception stops the study and is raised once every
    thread has stopped. The parameters the runs touch are read first and written
    back on each vehicle at the end. On Ctrl-C (``KeyboardInterrupt``) the runs
    going on are aborted on the firmware and each worker writes its parameters back
    (waiting at most ``_INTERRUPT_WAIT_S``) before the interrupt is re-raised.

    Parameters
    ----------
    vehicles : sequence of Vehicle
        Connected firmware (``Link.vehicle(sysid)`` for each of ``Link.vehicles()``).
    specs : sequence of RunSpec
        From :func:`build_matrix`.
    on_progress : callable(spec, fraction), optional
        Called while a run goes (fraction 0..1), from the worker thread of the
        firmware that runs it (thread name ``robustness-SYSID``).
    on_done : callable(result), optional
        Called when a run is finished (from a worker thread).
    notes : list of str, optional
        Receives a line for each vehicle dropped or parameter not restored.

    Returns
    -------
    list of RunResult
        In the order of ``specs``.
    """
    if not vehicles:
        raise GcsError("no firmware connected: the robustness matrix needs at least one vehicle")
    todo: deque[RunSpec] = deque(specs)
    results: dict[int, RunResult] = {}
    errors: list[BaseException] = []
    notes = [] if notes is None else notes
    cond = threading.Condition()
    state = {"in_flight": 0, "live": len(vehicles), "stop": False}
    touched = sorted({name for s in specs for name in s.params()})

    def finish(result: RunResult) -> None:
        results[result.spec.index] = result
        if on_done is not None:
            on_done(result)

    def next_spec() -> RunSpec | None:
        """The next run, or None when none is left (waits while others may requeue)."""
        with cond:
            while not todo and state["in_flight"] and not state["stop"]:
                cond.wait(0.2)
            if state["stop"] or not todo:
                return None
            state["in_flight"] += 1
            return todo.popleft()

    def drop(v: VehicleLike, exc: LinkError, spec: RunSpec | None) -> None:
        """Vehicle ``v`` stopped answering: hand its run on, or fail what is left."""
        with cond:
            state["live"] -= 1
            notes.append(f"firmware {v.sysid} dropped: {exc}")
            orphans = [] if spec is None else [spec]
            if state["live"] == 0:
                orphans += list(todo)
                todo.clear()
            elif spec is not None:
                todo.appendleft(spec)
                orphans = []
            if spec is not None:
                state["in_flight"] -= 1
            cond.notify_all()
        for o in orphans:
            finish(failed_run(o, f"no firmware left to run it: {exc}", sysid=v.sysid))

    def worker(v: VehicleLike, done: threading.Event) -> None:
        saved: dict[str, float] = {}
        try:
            try:
                saved = {name: v.param_get(name) for name in touched}
            except LinkError as exc:
                drop(v, exc, None)
                return
            while (spec := next_spec()) is not None:
                try:
                    result = _one_run(v, spec, on_progress)
                except LinkError as exc:
                    drop(v, exc, spec)
                    saved = {}  # nothing can be restored on a firmware that is gone
                    return
                with cond:
                    state["in_flight"] -= 1
                    cond.notify_all()
                finish(result)
        except BaseException as exc:  # surfaced in the main thread after join
            with cond:
                errors.append(exc)
                state["stop"] = True
                cond.notify_all()
        finally:
            for name, value in saved.items():
                try:
                    v.param_set(name, value)
                except LinkError as exc:  # gone: every other name would time out too
                    notes.append(f"firmware {v.sysid}: parameters not restored: {exc}")
                    break
                except GcsError as exc:
                    notes.append(f"firmware {v.sysid}: {name} not restored to {value}: {exc}")
            done.set()

    # a worker's own "done" flag, because Thread.is_alive() may turn False once a join
    # was interrupted by Ctrl-C while the thread is still running (CPython)
    dones = [threading.Event() for _ in vehicles]
    threads = [threading.Thread(target=worker, args=(v, d), name=f"robustness-{v.sysid}",
                                daemon=True) for v, d in zip(vehicles, dones, strict=True)]
    for th in threads:
        th.start()
    try:
        for th in threads:
            while th.is_alive():
                th.join(0.2)  # short joins keep the main thread responsive to Ctrl-C
    except KeyboardInterrupt:
        with cond:
            state["stop"] = True
            cond.notify_all()
        # Ctrl-C once left the firmware running its experiment to the end, and the
        # parameters unrestored (the link closed under the workers): abort, then wait
        # for each worker to see its run fail and write back what it saved.
        _abort_until_stopped(vehicles, dones)
        raise
    if errors:
        raise errors[0]
    return [results[s.index] for s in specs]


#: how long an interrupted study waits for its workers to restore the parameters (s)
_INTERRUPT_WAIT_S = 15.0


def _abort_until_stopped(vehicles: Sequence[VehicleLike], dones: Sequence[threading.Event],
                         wait_s: float = _INTERRUPT_WAIT_S) -> None:
    """Abort the experiments on ``vehicles`` until every worker has set its ``dones`` flag.

    The abort is repeated while a worker goes on, because one that was setting the
    parameters of its run when the stop came starts that run after the first abort.
    A vehicle with nothing running refuses the abort, one that is gone times out:
    both are ignored.
    """
    end = time.monotonic() + wait_s
    while not all(d.is_set() for d in dones) and time.monotonic() < end:
        for v in vehicles:
            try:
                v.abort()
            except GcsError:
                pass
        for d in dones:
            d.wait(0.3)


def _one_run(v: VehicleLike, spec: RunSpec,
             on_progress: Callable[[RunSpec, float], None] | None) -> RunResult:
    """One run on ``v``; a refusal or abort is a failed result, a lost link is raised."""
    c = spec.case
    try:
        for name, value in spec.params().items():
            v.param_set(name, value)
        progress = None
        if on_progress is not None:
            def progress(fraction: float, *_: Any) -> None:
                on_progress(spec, float(fraction))
        rid = v.run_experiment(c.profile, c.amplitude_m, c.duration_s, esyn_pct=0.0,
                               seed=spec.seed, progress=progress)
        rec = v.fetch_record(rid)
        # a record the metrics cannot read fails this run, not the study
        return analyse_run(spec, rec.columns, sysid=v.sysid, record_id=rid)
    except LinkError:
        raise
    except GcsError as exc:
        return failed_run(spec, str(exc), sysid=v.sysid)
