"""The C export against real fwsim records, bit for bit: replayed and in closed loop.

One fwsim (lockstep) runs nine experiments: FOPID, the FTC, QFT and PID, with and
without prefilter, healthy and leaking, saturating the valve and not, with and
without synthetic error. For each, ``gcs export c`` reads the controller from the
firmware over MAVLink (what a user runs), the export is compiled with the system
C compiler and:

* replayed: fed the record's reference and encoder sequence, its valve command
  (V Q40), r_f, e_r, e_syn and e_c equal the record's on every tick; where the
  reference is a whole number of um the um/uV API gives the record's command
  rounded to uV;
* in closed loop: the in-process plant driven by the C controller (the engine's
  tick order, noise and sensors) reproduces the fwsim record, every column.

Amplitudes travel as float32 (COMMAND_LONG): 15.625 mm, 62.5 mm and 125 mm are
float32 and whole um, so those records also go through the um API; 5 mm is not.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from c_export import load_export, need_cc, pos_q32, ref_q32, whole_um

from firmware_sim.control.controllers import (
    FOPID_THESIS,
    FTC_THESIS,
    PREFILTER_QFT,
    PREFILTER_THESIS,
)
from firmware_sim.control.fixedpoint import POS_SCALE, VOLT_SCALE
from ground_station.controller_params import gain_params, prefilter_params
from ground_station.export.vectors import q40_from_volts, uv_from_q40
from shared.records import RECORD_COLUMNS

pytestmark = pytest.mark.fil

DURATION = 3.0
SEED = 3

#: name -> (CTL_MODE, FOPID gains, prefilter, profile, amplitude m, esyn %, leak K_i, saturates)
CASES = {
    "fopid_step": (0, FOPID_THESIS, None, "step", 0.015625, 0.0, None, None),
    "fopid_pf_sine_leak": (0, FOPID_THESIS, PREFILTER_THESIS, "sine", 0.005, 0.0, 5e-8, False),
    "fopid_big_step": (0, FOPID_THESIS, None, "step", 0.0625, 0.0, None, True),
    "ftc_pf_alt_esyn_leak": (0, FTC_THESIS, PREFILTER_THESIS, "alternating_step", 0.015625,
                             20.0, 1e-7, False),
    "ftc_big_step_leak": (0, FTC_THESIS, None, "step", 0.0625, 0.0, 5e-8, True),
    "qft_pf_step": (1, FOPID_THESIS, PREFILTER_QFT, "step", 0.005, 0.0, None, False),
    "qft_big_step": (1, FOPID_THESIS, None, "step", 0.0625, 0.0, None, True),
    "pid_random_leak": (2, FOPID_THESIS, None, "random_step", 0.005, 0.0, 5e-8, False),
    "pid_pf_big_step_leak": (2, FOPID_THESIS, PREFILTER_THESIS, "step", 0.125, 0.0, 5e-8, True),
}
#: the closed-loop reruns (one per controller family, incl. leak, e_syn, saturation, PF)
CLOSED_LOOP = ("fopid_pf_sine_leak", "ftc_pf_alt_esyn_leak", "qft_big_step",
               "pid_pf_big_step_leak")


def _export_from_firmware(endpoint: str, out, esyn: float) -> dict:
    from ground_station.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["--connect", endpoint, "--json", "export", "c", "--out", str(out),
                   "--esyn", repr(esyn)])
    assert rc == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def runs(fwsim_shared, shared_link, tmp_path_factory):
    """name -> (record, export folder, export JSON, RUN_EXPERIMENT params as sent)."""
    need_cc()
    v = shared_link.vehicle(1)
    v.param_set("SUP_ERR_MAX", 0.2)  # the 125 mm steps pass 50 mm of error on the way
    out = {}
    for name, (mode, gains, pf, profile, amp, esyn, leak, _) in CASES.items():
        values = {"CTL_MODE": mode, **gain_params(gains), **prefilter_params(pf)}
        for key, val in values.items():
            v.param_set(key, val)
        leak_arg = math.nan if leak is None else leak
        rid = v.run_experiment(profile, amp, DURATION, esyn_pct=esyn, seed=SEED,
                               leak_ki=leak_arg)
        rec = v.fetch_record(rid)
        folder = tmp_path_factory.mktemp(name)
        data = _export_from_firmware(fwsim_shared.endpoint, folder, esyn)
        sent = tuple(float(np.float32(x)) for x in (
            {"step": 0, "alternating_step": 1, "random_step": 2, "sine": 3}[profile], amp,
            DURATION, esyn, SEED, 0, leak_arg))
        out[name] = (rec, folder, data, sent)
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_replays_the_record_bit_for_bit(runs, name):
    rec, folder, data, _ = runs[name]
    mode, gains, pf, _, _, esyn, leak, saturates = CASES[name]
    c = rec.columns
    n = int(round(DURATION * 1000))
    assert c["u"].size == n  # a whole run, not aborted
    assert data["controller"]["mode"] == {0: "fopid", 1: "qft", 2: "pid"}[mode]
    assert data["controller"]["origin"] == "firmware sysid 1"
    assert (data["controller"]["prefilter"] is None) == (pf is None)
    assert (np.max(np.abs(c["Q_leak"])) > 0) == (leak is not None)
    ctl = load_export(folder)
    u, sig = ctl.run_q(ref_q32(c["r"]), pos_q32(c["y"]))
    assert np.array_equal(u, q40_from_volts(c["u"]))
    for i, col in enumerate(("r_f", "e_r", "e_syn", "e_c")):
        assert np.array_equal(sig[:, i] / POS_SCALE, c[col]), col
    assert (np.count_nonzero(c["e_syn"]) > 0) == (esyn != 0)
    held = (sig[:, 5] == 1) & ((sig[:, 4] > 0) == (sig[:, 3] > 0)) & (sig[:, 3] != 0)
    if saturates is True:
        assert np.count_nonzero(np.abs(c["u"]) == 10.0) > 20
        assert np.count_nonzero(held) > 0  # the anti-windup acted, and equally
    elif saturates is False:
        assert np.max(np.abs(c["u"])) < 10.0
    ref_um = whole_um(c["r"])
    if CASES[name][3] in ("step", "alternating_step") and CASES[name][4] != 0.005:
        assert ref_um is not None  # 15.625 / 62.5 / 125 mm are whole um in float32
    if ref_um is not None:
        ctl.reset()
        pos_um = np.round(c["y"] * 1e6).astype(np.int32)
        assert np.array_equal(ctl.run_um(ref_um, pos_um), uv_from_q40(u))


def _closed_loop(setup, ctl) -> dict[str, np.ndarray]:
    """The engine's tick (firmware_sim/engine.py _run) with the C controller in the loop."""
    from firmware_sim.plant import leak_flow_lpm, plant_tick
    from firmware_sim.plant.config import P_ENCODER_RES, P_NOISE_P
    from firmware_sim.plant.model import P_1, P_2, X_P

    n = setup.n_ticks
    x = setup.x0.copy()
    noise = np.random.default_rng((int(setup.seed), int(setup.plant_seed))).standard_normal(
        (n, 2))
    p = setup.plant
    res, std = p[P_ENCODER_RES], p[P_NOISE_P]
    res_fx = int(np.round(res * POS_SCALE))
    cols = {name: np.zeros(n) for name in RECORD_COLUMNS}
    ctl.reset()
    for k in range(n):
        count = math.floor(x[X_P] / res + 0.5)
        r = setup.reference[k]
        u_q, sig = ctl.step_q(int(ref_q32(r)), count * res_fx)
        u = u_q / VOLT_SCALE
        row = {"t": k * 1e-3, "r": r, "r_f": sig[0] / POS_SCALE, "y": count * res,
               "e_r": sig[1] / POS_SCALE, "e_syn": sig[2] / POS_SCALE,
               "e_c": sig[3] / POS_SCALE, "u": u, "P1": x[P_1] + std * noise[k, 0],
               "P2": x[P_2] + std * noise[k, 1],
               "Q_leak": leak_flow_lpm(x, setup.leak_ki[k], p)}
        for name, value in row.items():
            cols[name][k] = value
        plant_tick(x, u, setup.load_force[k], setup.leak_ki[k], p, int(setup.n_sub))
    return cols


@pytest.mark.parametrize("name", CLOSED_LOOP)
def test_plant_driven_by_the_c_controller_gives_the_fwsim_record(runs, name):
    from firmware_sim.node.run_setup import setup_from_params

    rec, folder, _, sent = runs[name]
    # the firmware's parameters at run time and the command's float32 arguments
    setup, _ = setup_from_params(rec.meta["params"], sent, lambda rid: None)
    cols = _closed_loop(setup, load_export(folder))
    for col in RECORD_COLUMNS:
        assert np.array_equal(cols[col], rec.columns[col]), col
