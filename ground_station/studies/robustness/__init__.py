"""The chapter-5 robustness study: FOPID against QFT and PID over a matrix of plants.

Structure
---------
* :func:`build_matrix` -- pure: the cases (plant settings x reference) times the
  controllers, as :class:`RunSpec` values. Each spec knows every parameter it
  needs (:meth:`RunSpec.params`), so a run is fully determined by its spec and
  does not depend on what an earlier run left on the firmware.
* :func:`analyse_run` -- pure: the metrics of one record (:mod:`ground_station.metrics`).
* :func:`summarise` and :func:`summary` -- pure: a summary per controller and a
  verdict per thesis claim, stated from the data whatever it says.
* :func:`run_matrix` -- the thin runner: one thread per connected vehicle pulls
  specs from a shared queue, sets the parameters, runs the experiment through the
  link, fetches the record and analyses it. Parameters it touched are restored
  on each vehicle at the end.
* :func:`build_report` -- Markdown report with PNG plots in the style of the
  thesis's Figs. 5.7-5.15 (position and valve command against time, one figure per
  case with the three controllers overlaid).

Conventions: SI units inside; the JSON keys of ``gcs robustness --json`` are in
:meth:`RunResult.as_dict` (docs/contract.md names ``controller, spring_kn_m,
mass_add_kg, slaves, profile, settling_s, overshoot_pct, iae, hunting_um,
u_rms``; the others are extra). Metrics that do not apply to a run (settling of
a sine, hunting under a sine load) are ``None`` in JSON.

Metric windows per kind of case:

* ``step`` (profile 0, springs, masses, slaves, sudden contact): one step at t = 0;
  hunting in the second half of the record.
* ``multistep`` (alternating and random steps): per-segment metrics
  (:func:`~ground_station.metrics.segment_metrics`); settling is the mean over
  the segments that settled, overshoot the worst; hunting in the second half of
  the last segment.
* ``sine``: tracking metrics; no settling, overshoot or hunting.
* ``load_step`` / ``load_sine``: the 5 mm step is measured before the load starts;
  after it, the peak deviation ``load_peak_dev_m`` and (step load) the recovery
  time into the step's settling band; hunting (step load only) in the second half
  of the loaded interval.
"""

from shared.lazy_exports import reexport

# the submodules' names, imported on first use (numpy, rich... only when needed)
__getattr__, __dir__ = reexport(__name__, ("analysis", "config", "report", "runner", "summary"))
