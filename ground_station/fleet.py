"""One fleet runner: work spread over every connected firmware, one lane each.

The design, the leakage study and the robustness study all run many experiments
over one or several firmware. They share this machinery, so it behaves the same
everywhere:

* **Lanes.** A :class:`FleetLane` is one firmware and what was set on it. Its
  :meth:`~FleetLane.set_params` uploads only the values that differ from what the
  lane last set, and notes each parameter's value before the lane first changed
  it; :meth:`~FleetLane.restore` puts those back (except the names to ``keep``).
* **Work.** :meth:`Fleet.map` applies ``fn(lane, item)`` to every item, one worker
  thread per lane pulling from a shared queue (a faster firmware does more), the
  results in item order.
* **Failures.** An exception of the caller's ``expected`` types (a run the firmware
  refused or aborted) is that item's result. A firmware that stops answering
  (:class:`~ground_station.errors.LinkError`) is dropped and its item goes back to
  the queue for the others; when no lane is left, the items still to do fail with
  the reason (``on_orphan``) or the error is raised. Any other exception stops
  the work: the experiments running elsewhere are aborted and the error is raised
  once every worker has stopped.
* **Ctrl-C.** The experiments running on the firmware are aborted, repeatedly,
  until every worker has returned (one that was setting parameters when the stop
  came would start its run after a first abort), then the interrupt is re-raised.
  :meth:`Fleet.restoring` then puts the parameters back.

Anything with ``name``, ``set_params``, ``restore`` and ``abort`` can be a lane
(the design's in-process lane for its maths tests is one).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from ground_station.errors import GcsError, LinkError

__all__ = ["Fleet", "FleetLane", "INTERRUPT_WAIT_S"]

T = TypeVar("T")
R = TypeVar("R")

#: how long an interrupted map waits for its workers to stop (s)
INTERRUPT_WAIT_S = 15.0


class FleetLane:
    """One firmware (a :class:`ground_station.link.Vehicle`) and what was set on it.

    Parameters
    ----------
    vehicle : Vehicle
        Needs ``sysid``, ``param_get_many``, ``param_set_many``, ``param_set`` and
        ``abort`` (:class:`~ground_station.link.Vehicle`).
    """

    def __init__(self, vehicle: Any) -> None:
        self.vehicle = vehicle
        self.sysid = int(getattr(vehicle, "sysid", 0))
        self.name = f"sysid {self.sysid}"
        self._set: dict[str, float] = {}
        #: each parameter's value before this lane first set it (what restore() puts back)
        self.saved: dict[str, float] = {}

    def set_params(self, values: dict[str, float]) -> None:
        """Set the parameters whose value differs from what this lane last set.

        All at once: the values before the first change are read in one batch, the
        changes sent in another, each confirmed by its own PARAM_VALUE
        (:meth:`~ground_station.link.Vehicle.param_set_many`).
        """
        changed = {n: float(v) for n, v in values.items() if self._set.get(n) != float(v)}
        first = [n for n in changed if n not in self.saved]
        if first:
            self.saved.update(self.vehicle.param_get_many(first))
        if changed:
            begin = getattr(self.vehicle, "begin_overrides", None)
            if begin is not None and not getattr(self.vehicle, "overriding", True):
                # experiment settings are overrides the firmware never stores, and puts
                # back itself if this ground station dies (firmware_sim/node/overrides.py)
                begin()
            self.vehicle.param_set_many(changed)
            self._set.update(changed)

    def restore(self, keep: Iterable[str] = ()) -> list[str]:
        """Put back every parameter this lane changed, except those named in ``keep``.

        Parameters
        ----------
        keep : iterable of str
            Names to leave as they are (e.g. the final design's upload).

        Returns
        -------
        list of str
            A note for each parameter that could not be put back (empty when all were).
        """
        keep = set(keep)
        if getattr(self.vehicle, "overriding", False):
            return self._end_overrides(keep)
        back = {n: v for n, v in self.saved.items() if n not in keep}
        try:
            self.vehicle.param_set_many(back)  # the usual case: all put back at once
        except LinkError as exc:
            return [f"firmware {self.sysid}: parameters not restored: {exc}"]
        except GcsError:
            pass  # one refused: one at a time below, to say which
        else:
            for name in back:
                del self.saved[name]
                self._set.pop(name, None)  # the next run uploads it again
            return []
        notes = []
        for name, value in list(self.saved.items()):
            if name in keep:
                continue
            try:
                self.vehicle.param_set(name, value)
            except LinkError as exc:  # gone: every other name would time out too
                notes.append(f"firmware {self.sysid}: parameters not restored: {exc}")
                break
            except GcsError as exc:
                notes.append(f"firmware {self.sysid}: {name} not restored to {value}: {exc}")
                continue
            del self.saved[name]
            self._set.pop(name, None)  # the next run uploads it again
        return notes

    def _end_overrides(self, keep: set[str]) -> list[str]:
        """:meth:`restore` of an override session: the firmware puts back every
        override itself; the names to keep are then set again, stored."""
        kept = {n: self._set[n] for n in keep if n in self._set}
        try:
            self.vehicle.end_overrides()
        except GcsError as exc:
            return [f"firmware {self.sysid}: experiment overrides not ended: {exc} (the "
                    f"firmware reverts them itself once this ground station is silent)"]
        self.saved.clear()
        self._set.clear()  # the next run uploads again
        if not kept:
            return []
        try:
            self.vehicle.param_set_many(kept)
        except GcsError as exc:
            return [f"firmware {self.sysid}: {sorted(kept)} not kept: {exc}"]
        self._set.update(kept)
        return []

    def abort(self) -> None:
        """Stop the experiment running on this firmware, if any (ABORT_EXPERIMENT)."""
        try:
            self.vehicle.abort()
        except GcsError:
            pass  # nothing was running there (DENIED), or the link is already gone


class Fleet:
    """Lanes over the connected firmware, and the work spread over them.

    Parameters
    ----------
    lanes : sequence of lane
        :class:`FleetLane` (or compatible) objects, one per firmware.
    """

    def __init__(self, lanes: Sequence[Any]) -> None:
        if not lanes:
            raise GcsError("no firmware to run on (expected at least one connected firmware)")
        self.lanes = list(lanes)
        self.notes: list[str] = []
        self._free: deque[Any] = deque(self.lanes)
        self._free_cond = threading.Condition()

    @classmethod
    def of(cls, vehicles: Sequence[Any]) -> Fleet:
        """A fleet with one plain :class:`FleetLane` per vehicle."""
        return cls([FleetLane(v) for v in vehicles])

    @property
    def parallel(self) -> int:
        """How many items can run at once."""
        return len(self.lanes)

    # --- one lane at a time ----------------------------------------------------------
    @contextmanager
    def lease(self, lane: Any = None) -> Iterator[Any]:
        """Borrow a free lane (``lane`` itself if given), blocking until it is free.

        A lane runs one thing at a time: :meth:`map`'s workers lease theirs too, so a
        sequence of runs on a leased lane never interleaves with other work on it.
        """
        with self._free_cond:
            while not self._free or (lane is not None and lane not in self._free):
                self._free_cond.wait()
            if lane is None:
                lane = self._free.popleft()
            else:
                self._free.remove(lane)
        try:
            yield lane
        finally:
            with self._free_cond:
                self._free.append(lane)
                self._free_cond.notify_all()

    # --- parameters ------------------------------------------------------------------
    def abort(self) -> None:
        """Stop the experiments running on every firmware."""
        for lane in self.lanes:
            lane.abort()

    def restore(self, keep: Iterable[str] = ()) -> list[str]:
        """Put back every parameter the lanes changed (except ``keep``); notes of failures.

        Parameters
        ----------
        keep : iterable of str
            Names to leave as they are.

        Returns
        -------
        list of str
            What could not be restored (also appended to :attr:`notes`).
        """
        keep = list(keep)
        notes = [n for lane in self.lanes for n in lane.restore(keep)]
        self.notes += notes
        return notes

    @contextmanager
    def restoring(self, *, always: bool = False) -> Iterator[Fleet]:
        """Put the parameters back if the body fails (or, with ``always``, in any case).

        On an error or Ctrl-C the running experiments are aborted first, then every
        parameter a lane set goes back to its value before; a restore failure never
        hides the original error. Without ``always`` a body that completes decides
        itself what stays (:meth:`restore` with ``keep``).
        """
        try:
            yield self
        except BaseException:
            self.abort()
            self.restore()
            raise
        if always:
            self.restore()

    # --- many items ----------------------------------------------------------------------
    def map(
        self,
        fn: Callable[[Any, T], R],
        items: Iterable[T],
        *,
        expected: tuple[type[BaseException], ...] = (),
        on_done: Callable[[int, R | BaseException], None] | None = None,
        on_orphan: Callable[[T, LinkError], R] | None = None,
    ) -> list[R | BaseException]:
        """Apply ``fn(lane, item)`` to every item over the lanes; results in item order.

        Parameters
        ----------
        fn : callable
            Does one item on one lane.
        items : iterable
            The work.
        expected : tuple of exception types
            Failures that are an item's result (returned in its slot), not an error.
        on_done : callable(index, result), optional
            Called (from the worker's thread) as each item finishes.
        on_orphan : callable(item, LinkError), optional
            The result of an item left when no firmware answers any more; without it
            the :class:`LinkError` is raised.

        Returns
        -------
        list
            ``fn``'s result, or the ``expected`` exception, per item.
        """
        items = list(items)
        run = _Run(self, fn, items, expected, on_done, on_orphan)
        return run.go()


class _Run:
    """The state of one :meth:`Fleet.map` call (its queue, workers and failures)."""

    def __init__(self, fleet: Fleet, fn: Callable, items: list, expected: tuple,
                 on_done: Callable | None, on_orphan: Callable | None) -> None:
        self.fleet, self.fn, self.items = fleet, fn, items
        self.expected, self.on_done, self.on_orphan = expected, on_done, on_orphan
        self.todo: deque[int] = deque(range(len(items)))
        self.results: dict[int, Any] = {}
        self.errors: list[BaseException] = []
        self.cond = threading.Condition()
        self.in_flight = 0
        self.live = len(fleet.lanes)
        self.stop = False

    def go(self) -> list:
        lanes = self.fleet.lanes
        if len(lanes) == 1 or len(self.items) <= 1:
            # in the caller's thread: its Ctrl-C reaches the work directly
            done = threading.Event()
            try:
                self._work(lanes[0], done)
            except KeyboardInterrupt:
                self.fleet.abort()
                raise
        else:
            dones = [threading.Event() for _ in lanes]
            threads = [threading.Thread(target=self._work, args=(lane, d), daemon=True,
                                        name=f"fleet-{getattr(lane, 'name', i)}")
                       for i, (lane, d) in enumerate(zip(lanes, dones, strict=True))]
            for th in threads:
                th.start()
            try:
                # a worker's own flag, not Thread.is_alive(): after a join interrupted by
                # Ctrl-C, is_alive() may turn False while the thread still runs (CPython)
                for d in dones:
                    while not d.wait(0.2):
                        pass
            except KeyboardInterrupt:
                with self.cond:
                    self.stop = True
                    self.cond.notify_all()
                self._abort_until_stopped(dones)
                raise
        if self.errors:
            raise self.errors[0]
        return [self.results[i] for i in range(len(self.items))]

    def _next(self) -> int | None:
        """The next item, or None when none is left (waits while others may requeue)."""
        with self.cond:
            while not self.todo and self.in_flight and not self.stop:
                self.cond.wait(0.2)
            if self.stop or not self.todo:
                return None
            self.in_flight += 1
            return self.todo.popleft()

    def _finish(self, i: int, result: Any) -> None:
        with self.cond:
            self.results[i] = result
        if self.on_done is not None:
            self.on_done(i, result)

    def _drop(self, lane: Any, exc: LinkError, i: int | None) -> None:
        """``lane`` stopped answering: hand its item on, or fail what is left."""
        with self.cond:
            self.live -= 1
            self.fleet.notes.append(f"firmware {getattr(lane, 'sysid', '?')} dropped: {exc}")
            if i is not None:
                self.in_flight -= 1
                self.todo.appendleft(i)
            orphans = []
            if self.live == 0:
                orphans = list(self.todo)
                self.todo.clear()
            self.cond.notify_all()
        if orphans and self.on_orphan is None:
            with self.cond:
                self.errors.append(exc)
                self.stop = True
            return
        for o in orphans:
            self._finish(o, self.on_orphan(self.items[o], exc))

    def _fail(self, exc: BaseException) -> None:
        with self.cond:
            self.errors.append(exc)
            first = not self.stop
            self.stop = True
            self.cond.notify_all()
        if first:
            self.fleet.abort()  # the others return now instead of running to their end

    def _work(self, lane: Any, done: threading.Event) -> None:
        try:
            with self.fleet.lease(lane):
                self._loop(lane)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: B036 - surfaced in the caller's thread
            self._fail(exc)
        finally:
            done.set()

    def _loop(self, lane: Any) -> None:
        while (i := self._next()) is not None:
            try:
                result = self.fn(lane, self.items[i])
            except LinkError as exc:  # before ``expected``: a LinkError is a GcsError too
                self._drop(lane, exc, i)
                return
            except self.expected as exc:
                result = exc
            with self.cond:
                self.in_flight -= 1
                self.cond.notify_all()
            self._finish(i, result)

    def _abort_until_stopped(self, dones: Sequence[threading.Event],
                             wait_s: float = INTERRUPT_WAIT_S) -> None:
        end = time.monotonic() + wait_s
        while not all(d.is_set() for d in dones) and time.monotonic() < end:
            self.fleet.abort()
            for d in dones:
                d.wait(0.3)
