"""The ground station's link client: connect, parameters, experiments, records, telemetry.

Used by every ``gcs`` command and by the tests::

    from ground_station.link import connect

    with connect(connect=["tcp/127.0.0.1:7447"]) as link:
        v = link.vehicle()                       # the only/first firmware seen
        v.param_set("FOPID_KP", 150.0)
        rid = v.run_experiment(0, 0.005, 2.0, progress=lambda f: print(f))
        rec = v.fetch_record(rid)                # shared.records.Record
        rec.columns["y"]

A :class:`Link` holds one transport (zenoh, the default, or a pymavlink
connection string with ``mavlink=``), decodes everything that arrives on a
background thread, sends a GCS HEARTBEAT at 1 Hz to every firmware it knows,
and hands messages to whoever waits for them. Every failure a user can cause
surfaces as :class:`ground_station.errors.GcsError` (``LinkError`` when nobody
answers, ``RejectedError`` when the firmware refused and said why).

Time-outs are wall seconds. Long operations (experiments, downloads) use an
*idle* time-out that restarts with every sign of progress from the firmware,
so they hold in both clocks: a lockstep run finishes in milliseconds, a
realtime run takes its duration, and both report progress at least every 0.5 s.
"""

from ground_station.link.commands import CommandFailed
from ground_station.link.core import Link, Subscription, connect
from ground_station.link.vehicle import Vehicle

__all__ = ["CommandFailed", "Link", "Subscription", "Vehicle", "connect"]
