"""The matrix over the link: the runs spread over every connected firmware."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from ground_station.errors import GcsError, LinkError
from ground_station.fleet import Fleet, FleetLane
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
    """Run the matrix over the vehicles with the fleet runner (:mod:`ground_station.fleet`).

    Faster vehicles do more runs. A run the firmware refuses or aborts (a
    :class:`GcsError`) becomes a failed :class:`RunResult` with the reason. A
    vehicle that stops answering (a :class:`LinkError`) is dropped: its run goes to
    the others, or, when it was the last one, that run and every run not yet made
    fail with the reason. Any other exception stops the study. The parameters the
    runs touch are written back on each vehicle at the end, also after an error or
    Ctrl-C (which first aborts the runs going on, repeatedly, until every worker
    has stopped).

    Parameters
    ----------
    vehicles : sequence of Vehicle
        Connected firmware (``Link.vehicle(sysid)`` for each of ``Link.vehicles()``).
    specs : sequence of RunSpec
        From :func:`build_matrix`.
    on_progress : callable(spec, fraction), optional
        Called while a run goes (fraction 0..1), from the worker thread of the
        firmware that runs it.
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
    fleet = Fleet.of(vehicles)

    def done(_: int, result: RunResult) -> None:
        if on_done is not None:
            on_done(result)

    def orphan(spec: RunSpec, exc: LinkError) -> RunResult:
        return failed_run(spec, f"no firmware left to run it: {exc}")

    try:
        with fleet.restoring(always=True):
            return fleet.map(lambda lane, spec: _one_run(lane, spec, on_progress), specs,
                             on_done=done, on_orphan=orphan)
    finally:
        if notes is not None:
            notes += fleet.notes


def _one_run(lane: FleetLane, spec: RunSpec,
             on_progress: Callable[[RunSpec, float], None] | None) -> RunResult:
    """One run on ``lane``; a refusal or abort is a failed result, a lost link is raised."""
    c = spec.case
    v = lane.vehicle
    try:
        lane.set_params(spec.params())
        progress = None
        if on_progress is not None:
            def progress(fraction: float, *_: Any) -> None:
                on_progress(spec, float(fraction))
        rid = v.run_experiment(c.profile, c.amplitude_m, c.duration_s, esyn_pct=0.0,
                               seed=spec.seed, progress=progress)
        rec = v.fetch_record(rid)
        # a record the metrics cannot read fails this run, not the study
        return analyse_run(spec, rec.columns, sysid=lane.sysid, record_id=rid)
    except LinkError:
        raise
    except GcsError as exc:
        return failed_run(spec, str(exc), sysid=lane.sysid)
