"""The IFT search against a derivative-free optimum of the same cost (issue 12, deliverable 4).

On the in-process runner (the firmware's own compiled loop), with the pipeline's own
settings: the chirp identification gives the stability guard, the base IFT runs from
eq. 5.53's start, the synthetic-error campaign gives beta of the 65 % mode, whose IFT
runs from eq. 6.7's start. Nelder-Mead from the same start, on the same cost, with the
same guard, must not find a J more than 10 % below the IFT's.
"""

from __future__ import annotations

import numpy as np
import pytest

from ground_station.design import design_stages, synthetic
from ground_station.design.blas import single_threaded_blas
from ground_station.design.fopid_model import FopidModel
from ground_station.design.ift import run_ift
from ground_station.design.pipeline import DesignSettings, _ift_settings
from ground_station.design.reference_search import compare, nelder_mead_reference
from ground_station.design.runner import PROFILE_VARIABLE, ExperimentSpec, InProcessLane

pytestmark = pytest.mark.slow


class _OneLane:
    """The runner interface the identification stage needs, on one in-process lane."""

    def __init__(self, lane: InProcessLane) -> None:
        self.lane = lane
        self.lanes = [lane]

    def run(self, spec):
        return self.lane.run(spec)


@pytest.fixture(scope="module")
def setup():
    single_threaded_blas()
    s = DesignSettings()
    lane = InProcessLane()
    model = FopidModel()
    ident = design_stages.identify(_OneLane(lane), s.ident_amplitude, s.ident_duration,
                                   s.seed + 1)
    guard = design_stages.stability_guard(model, ident.guard_model)
    return s, lane, model, guard


def _check(setup, settings):
    s, lane, model, guard = setup
    res = run_ift(lane, s.rho0, settings, model, guard)
    ref = nelder_mead_reference(lane, settings, s.rho0, model, s.reference_evals, guard=guard)
    cmp = compare(res.J, ref)
    print(f"e_syn {settings.esyn:g} %: IFT J {res.J:.4g} ({res.runs} runs), Nelder-Mead "
          f"{ref.J:.4g} ({ref.evals} runs): gap {100 * cmp['gap']:+.1f} %")
    assert res.J < ref.J0  # both start at the same point; the IFT moved down
    assert cmp["within"], cmp
    # and the reference itself is a real search: it improved on the start
    assert ref.J < 0.9 * ref.J0
    return res, ref


def test_base_mode_ift_is_within_10_percent_of_nelder_mead(setup):
    s = setup[0]
    _check(setup, _ift_settings(s, 0.0, s.alpha_s, s.base_max_runs))


def test_65_percent_mode_ift_is_within_10_percent_of_nelder_mead(setup):
    s, lane, model, guard = setup
    base = run_ift(lane, s.rho0, _ift_settings(s, 0.0, s.alpha_s, s.base_max_runs), model,
                   guard)
    esyn = sorted(s.esyn)
    camp = [lane.run(ExperimentSpec(profile=PROFILE_VARIABLE, amplitude=s.campaign_amplitude,
                                    duration=s.campaign_duration, gains=tuple(base.rho),
                                    esyn=e, seed=s.seed)) for e in esyn]
    beta = synthetic.analyse_modes(esyn, [r["e_r"] for r in camp], "db8", s.level).betas()
    res, ref = _check(setup, _ift_settings(s, 65.0, beta[65.0], s.mode_max_runs))
    assert np.isfinite(res.J) and res.runs <= s.mode_max_runs
