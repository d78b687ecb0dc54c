"""Step-response metrics and a hunting (limit-cycle) detector.

Conventions
-----------
* Plain 1-D float arrays in (SI units: s, m, V), a frozen dataclass out; every
  result has ``as_dict()`` giving JSON-ready values (non-finite floats become
  ``None``, because JSON has no NaN).
* A *step* goes from the level ``r0`` before it to the final reference ``r1``
  at the step time ``t0``; its size is ``d = r1 - r0``. When the reference
  changes inside the record, ``t0`` is the first change and ``r0`` the value
  before it; when it is constant, the step is taken at ``t[0]`` from the first
  measured output ``y[0]`` to ``r[0]`` (a record that starts with the reference
  already applied).
* Settling time: the time, counted from ``t0``, after which ``|y - r1|`` stays
  within ``band * |d|`` (at least ``min_band_m``) to the end of the window (2 %
  band by default). A response that is outside the band at the last sample, or
  inside it for less than ``min_hold_frac`` of the window, has not settled:
  ``settled`` is False and ``settling_s`` is NaN.
* Overshoot: the largest excursion of ``y`` past ``r1`` in the direction of the
  step, in percent of ``|d|`` (0 when ``y`` never passes ``r1``).
* Steady-state error: the mean of ``r - y`` over the last ``steady_frac`` of
  the window (10 % by default).
* IAE: the trapezoidal integral of ``|r - y|`` over the window (m s).
* Rise time: from the first crossing of 10 % of the step to the first crossing
  of 90 % (NaN when 90 % is never reached).
* Valve: ``u_rms`` is the RMS of ``u`` over the window, ``saturation_s`` the time
  with ``|u| >= u_max`` (within a relative 1e-6, because the firmware saturates
  to exactly ``u_max``).

Hunting is a sustained oscillation of several encoder counts at steady state
(stick-slip against an integer-order integrator, thesis ch. 5). The detector
(:func:`detect_hunting`) tells it from quantisation flicker (+-1 count) and from
noise by asking for (i) a median per-cycle peak-to-peak swing of at least
``2 * min_counts`` counts, cycles being counted by a Schmitt trigger whose
hysteresis is wider than the flicker, (ii) at least ``min_cycles`` cycles and
(iii) regular cycles: the coefficient of variation of the cycle periods at
most ``max_period_cv``, which random crossings caused by noise do not meet.
"""

from ground_station.metrics import hunting, response, results
from ground_station.metrics.hunting import *  # noqa: F403
from ground_station.metrics.response import *  # noqa: F403
from ground_station.metrics.results import *  # noqa: F403

__all__ = [*hunting.__all__, *response.__all__, *results.__all__]
