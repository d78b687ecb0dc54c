"""The chapter-4 leakage study: every measure of P1 at four leakage levels (thesis Tables 4.3, 4.4).

Levels NL / SL / ML / LL aim at the thesis's 0.09 / 0.22 / 0.65 / 1.19 L/min
(the rig's healthy seal already leaked 0.09 L/min, so NL is a small K_i, not 0).
They are set through each run's K_i override: a first guess from the holding
pressure drop (:func:`ground_station.studies.leak.ki_guess`), then two
calibration runs, at the NL and LL guesses, fit the measured flow as a power
law ``Q = c K_i^p`` (:func:`calibrate_ki`). The seal flow would be
proportional to K_i (p = 1) at a fixed pressure drop; a leak also lowers the
drop it works across, so p < 1 and one proportional scale misses the small
levels. Each level is run ``repeats`` times with
seeds ``seed0, seed0+1, ...``; each record's chamber-1 pressure P1 goes through
:func:`~ground_station.analysis.pipeline.analyze_series`.

Table 4.3 lists the measures per level (mean over runs, given only when every
run has the measure) with the measured leakage (mean ``|Q_leak|`` of the runs);
Table 4.4 the percent change of each against NL, ``100 (v - v_NL) / v_NL``
(:func:`ground_station.wavelets.percent_change`), and beside the thesis's
``delta = (H - F) / H`` the same in its convention. The thesis's own tables
are in :mod:`.thesis`.
The most sensitive measure is the one with the largest change at LL among
those whose change grows monotonically with the leakage (all measures if none does).

The maths (:func:`summarize`, :func:`percent_table`, :func:`most_sensitive`)
are pure; :func:`run_study` is the thin runner over one
:class:`ground_station.link.Vehicle`.
"""

from shared.lazy_exports import reexport

# the submodules' names, imported on first use (numpy, rich... only when needed)
__getattr__, __dir__ = reexport(__name__, ("analysis", "config", "report", "runner",
                                          "thesis_tables"))
