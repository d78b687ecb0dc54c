"""The d4 leakage study (thesis ch. 4.4, Tables 4.5-4.8) and the monitor's detection figures.

Two campaigns, both made of ordinary experiments run through the link:

Sensitivity (the thesis's study)
    For each profile (default: 5 mm step and the variable step, 160 kN/m
    spring) and each leakage level (healthy plus about 0.59, 1.25 and
    1.94 L/min), ``repeats`` seeded runs. Per run the RMS of the db8 details
    d1..d5 of the displacement error ``e_r`` over the whole record
    (:func:`ground_station.wavelets.multilevel_rms`, symmetric extension, as
    the thesis's ``wavedec(..., 'db8', 5)``); per level the mean over runs and
    the change ``delta = 100 (rms - rms_healthy) / rms_healthy`` (thesis
    eq. 4.33). The most sensitive level is chosen from the data: among the
    detail levels whose change is monotonic in the leakage on every profile,
    the one whose smallest change over the profiles at the largest leakage is
    the largest.

Detection (beyond the thesis)
    Runs with the reference moving (default: the 0.5 Hz sine; random steps
    make each window's d4 follow the step sizes, see docs/leak-study.md), each
    with a nuisance sine load drawn from its seed (amplitude, frequency and a
    start after the baseline); on leaky runs the leakage appears at
    ``leak_t0`` mid-run. Each record's window values are the firmware's own
    (``meta["monitor"]``, what it sent as ``LEAK_D4``), or, when absent, the
    very kernel it runs replayed on ``e_r``
    (:func:`firmware_sim.leak_monitor.window_rms`, the same numbers bit for bit);
    they are fed to :class:`firmware_sim.leak_monitor.LeakMonitor`: a baseline
    captured over the first windows after the start-up window, then the alarm
    with hysteresis. For a grid of thresholds (``LKM_THR``) this gives per
    level the detection rate and mean time to alarm after the onset, and the
    false alarms per hour over all healthy monitored time (healthy runs plus
    the pre-onset part of leaky runs): the ROC. The recommended threshold is
    the lowest with no observed false alarm, times a safety ``margin``.

Leakage levels are asked in L/min and set through the run's K_i override. A
first guess is ``K_i = Q / sqrt(dp)`` with the step's holding pressure drop
``dp = K_ext * amplitude / A``; one calibration run at the largest level then
measures the flow the plant really gives and scales K_i (the plant's flow is
proportional to K_i at a given drop). The flow actually measured in every run
(``Q_leak`` column, mean of its magnitude while the leak is on and the
reference holds) is what the tables report.

The maths (:func:`run_features`, :func:`summarize_levels`,
:func:`choose_sensitive_level`, :func:`detection_analysis`) are pure
functions over :class:`shared.records.Record`; :func:`run_study` is the thin
runner over one or several :class:`ground_station.link.Vehicle`.
"""

from shared.lazy_exports import reexport

# the submodules' names, imported on first use (numpy, rich... only when needed)
__getattr__, __dir__ = reexport(__name__, ("analysis", "config", "detection", "report", "runner"))
