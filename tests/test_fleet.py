"""The one fleet runner over real firmware: order, spread, refusals, uploads, restore, loss."""

from __future__ import annotations

import pytest

from ground_station.errors import LinkError, RejectedError
from ground_station.fleet import Fleet, FleetLane

pytestmark = pytest.mark.fil


def _run(lane: FleetLane, item: tuple[float, float]) -> tuple[int, float]:
    """A short step with the spring ``k``; returns (sysid, the spring the record ran with)."""
    k, amplitude = item
    lane.set_params({"SIM_KEXT": k})
    rid = lane.vehicle.run_experiment(0, amplitude, 0.2)
    rec = lane.vehicle.fetch_record(rid)
    return lane.sysid, rec.meta["params"]["SIM_KEXT"]


def test_map_keeps_order_spreads_over_lanes_returns_refusals_and_restores(fwsim_factory):
    from ground_station.link import connect

    fws = [fwsim_factory(sysid=s) for s in (1, 2)]
    with connect(connect=[fw.endpoint for fw in fws]) as lk:
        lk.wait_vehicles(2, timeout=20.0)
        vs = [lk.vehicle(s) for s in (1, 2)]
        vs[1].param_set("SIM_KEXT", 123e3)
        fleet = Fleet.of(vs)
        springs = [45e3, 80e3, 160e3, 45e3, 80e3, 160e3, 45e3, 80e3]
        items = [(k, 0.002) for k in springs]
        items.insert(3, (80e3, 0.9))  # |amplitude| > 0.3 m: the firmware refuses it
        with fleet.restoring(always=True):
            out = fleet.map(_run, items, expected=(RejectedError,))
        assert isinstance(out[3], RejectedError) and "amplitude" in str(out[3])
        done = out[:3] + out[4:]
        assert [k for _, k in done] == pytest.approx(springs)  # in order, each its own spring
        assert {s for s, _ in done} == {1, 2}  # both firmware worked
        # each lane uploaded a spring only when it changed, and noted what was there first
        assert [lane.saved for lane in fleet.lanes] == [{}, {}]  # all put back
        assert vs[0].param_get("SIM_KEXT") == 80e3 and vs[1].param_get("SIM_KEXT") == 123e3


def test_a_lane_that_dies_is_dropped_and_when_none_is_left_the_rest_are_orphans(
        fwsim_factory):
    from ground_station.link import connect

    fws = [fwsim_factory(sysid=s) for s in (3, 4)]
    with connect(connect=[fw.endpoint for fw in fws], timeout=5.0) as lk:
        lk.idle_timeout = 3.0  # a dead firmware is given up after 3 s of silence, not 10
        lk.wait_vehicles(2, timeout=20.0)
        vs = [lk.vehicle(s) for s in (3, 4)]
        fleet = Fleet.of(vs)

        def run_or_die(lane: FleetLane, i: int) -> int:
            if i == 2:  # the firmware under this item dies while it runs
                fws[lane.sysid - 3].kill()
            lane.vehicle.run_experiment(0, 0.002, 0.2)
            return lane.sysid

        out = fleet.map(run_or_die, range(6),
                        on_orphan=lambda i, exc: ("orphan", type(exc).__name__))
        first_killed = [n for n in fleet.notes if "dropped" in n]
        assert len(first_killed) >= 1
        # item 2 went on to the other firmware, which the same item then killed too:
        # what was left became orphans, with the LinkError as the reason
        assert out[2] == ("orphan", "LinkError")
        assert all(o == ("orphan", "LinkError") or o in (3, 4) for o in out)
        assert not any(fw.alive() for fw in fws)


def test_without_on_orphan_the_last_link_error_is_raised(fwsim_factory):
    from ground_station.link import connect

    fw = fwsim_factory(sysid=5)
    with connect(connect=[fw.endpoint], timeout=5.0) as lk:
        lk.idle_timeout = 3.0
        fleet = Fleet.of([lk.vehicle(5, timeout=20.0)])
        fw.kill()
        with pytest.raises(LinkError):
            fleet.map(lambda lane, i: lane.vehicle.run_experiment(0, 0.002, 0.2), [1, 2])
        assert fleet.notes == [n for n in fleet.notes if n.startswith("firmware 5 dropped")]
        assert fleet.notes
