"""The comment block at the top of ``ctl_fx.c``: what the code computes, and why it is safe.

It states the continuous controller (and prefilter), the discretisation and
sample time, every section's Q format, the worst-case range of every node for
the documented input range (from :mod:`ground_station.export.bounds`) and the
argument that the C is defined behaviour on any C99 compiler.
"""

from __future__ import annotations

import math

from ground_station.export.bounds import SAT, RangeReport
from ground_station.export.tables import Cascade, FxController

__all__ = ["render_comment", "continuous_text"]

_LSB_PER_UNIT = {"um Q32": (2.0**32, "um"), "V Q40": (2.0**40, "V")}


def _g(v: float) -> str:
    return f"{v:.9g}"


def _root(v: complex) -> str:
    v = complex(v)
    if v.imag == 0.0:
        return _g(v.real)
    return f"{_g(v.real)}{'+' if v.imag > 0 else '-'}{_g(abs(v.imag))}j"


def _roots(values) -> str:
    return "[" + ", ".join(_root(v) for v in values) + "]"


def _zpk_lines(name: str, zeros, poles, gain: float) -> list[str]:
    return [f"  {name} {_g(gain)} prod(s - z) / prod(s - p),",
            f"      z = {_roots(zeros)} rad/s,",
            f"      p = {_roots(poles)} rad/s"]


def continuous_text(fx: FxController) -> list[str]:
    """Lines stating the continuous controller and prefilter with their numbers."""
    from firmware_sim.control.controllers import QFT_ZPK
    from shared.fractional import fopid_branches

    kw = fx.kwargs
    lines: list[str] = []
    if fx.mode == 0:
        kp, ki, kd, lam, mu = kw["gains"]
        lines += ["FOPID  C(s) = Kp + Ki s^-lambda + Kd s^mu  (thesis eq. 5.54 form), in V/m:",
                  f"  Kp = {_g(kp)}, Ki = {_g(ki)}, Kd = {_g(kd)}, lambda = {_g(lam)}, "
                  f"mu = {_g(mu)}",
                  "  s^alpha by Oustaloup's recursive approximation (thesis eqs. 5.36-5.38),",
                  f"  band wb = {_g(kw['wb'])} .. wh = {_g(kw['wh'])} rad/s, M' = "
                  f"{kw['m_prime']} ({2 * kw['m_prime'] + 1} zero/pole pairs):"]
        _, bi, bd = fopid_branches(kw["gains"], kw["wb"], kw["wh"], kw["m_prime"])
        lines += [f"  branch 0: Kp = {_g(kp)}"]  # the zpk lines follow
        lines += _zpk_lines("branch 1: Ki s^-lambda ~", bi.zeros, bi.poles, bi.gain)
        lines += _zpk_lines("branch 2: Kd s^mu ~", bd.zeros, bd.poles, bd.gain)
    elif fx.mode == 1:
        z, p, k = QFT_ZPK
        lines += ["QFT  C(s) = 3.21e7 (s+4.7)(s+42) / (s (s+29)(s^2+225s+250^2))",
                  "  (thesis eq. 4.1),",
                  f"  zeros {_roots(z)}, poles {_roots(p)} rad/s,",
                  f"  split C = k0/s + R(s), k0 = {_g(fx.controller.info['k0'])} V/(m s):",
                  "  branch 0: k0/s (integrating), branch 1: R(s)"]
    else:
        kp, ki, kd, tau = fx.controller.info["pid"]
        lines += ["PID  C(s) = Kp + Ki/s + Kd s/(tau s + 1)  (the firmware's nominal baseline),",
                  f"  Kp = {_g(kp)} V/m, Ki = {_g(ki)} V/(m s), Kd = {_g(kd)} V s/m, "
                  f"tau = {_g(tau)} s:",
                  "  branch 0: Kp, branch 1: Ki/s (integrating), branch 2: Kd s/(tau s + 1)"]
    pf = kw["prefilter"]
    if pf is None:
        lines += ["Prefilter  F(s) = 1 (PF_ENABLE = 0)"]
    else:
        k, zs, ps = pf
        num = "".join(f"(s + {_g(v)})" for v in zs) or "1"
        den = "".join(f"(s + {_g(v)})" for v in ps) or "1"
        lines += [f"Prefilter  F(s) = {_g(k)} {num} / {den}  (thesis eqs. 4.2, 6.18 form)"]
    es = kw["esyn_pct"]
    lines += [f"Synthetic error  e_syn = -(esyn/100) r_f, esyn = {_g(es)} %  (thesis eq. 6.2)"]
    return lines


def _format_table(cas: Cascade, who: str, out_fmt: str) -> list[str]:
    lines = []
    for bi, br in enumerate(cas.branches):
        integ = ", integrating (held by the anti-windup)" if br.integ else ""
        for si in range(br.first, br.end):
            s = cas.sections[si]
            q = " ".join(str(v) for v in s.q)
            lines.append(f"  {who} b{bi} s{si - br.first}: order {s.order}, shift {s.shift}: "
                         f"coefficients Q{31 - s.shift} (q 2^{s.shift - 31}), accumulator "
                         f"um Q{32 - s.shift}, state/out um Q32")
            lines.append(f"      q = {q}")
        lines.append(f"  {who} b{bi} gain: m 2^(e-31) = {br.m} 2^({br.e}-31) = "
                     f"{_g(br.m * 2.0 ** (br.e - 31))} (um Q32 -> {out_fmt}){integ}")
    return lines


def _bits(x: float) -> str:
    return "-" if x <= 0 else f"2^{math.log2(x):.1f}"


def _range_table(report: RangeReport) -> list[str]:
    lines = [f"  {'node':<28} {'|acc| <=':>10} {'|out| <=':>10} {'out in units':>16} "
             f"{'headroom':>9}"]
    for n in report.nodes:
        lsb, unit = _LSB_PER_UNIT[n.fmt]
        if n.rail:
            out_u = "rail (held)"
            extra = (f"  integrator: >= {n.ticks_to_rail:.3g} ticks at the largest input "
                     f"to reach the rail" if math.isfinite(n.ticks_to_rail) else "")
        else:
            out_u = f"{n.out / lsb:.4g} {unit}"
            extra = ""
        head = "-" if n.rail else f"{n.headroom_bits:.1f} bit"
        lines.append(f"  {n.name:<28} {_bits(n.acc):>10} {_bits(n.out):>10} {out_u:>16} "
                     f"{head:>9}")
        if extra:
            lines.append("   " + extra)
    return lines


_DEFINED = """No overflow and no undefined behaviour, for ANY input (C99):
  * int64_t / int32_t are exact-width two's-complement types (C99 7.18.1.1).
  * Every stored value and every add operand is within +-SAT = +-(2^62 - 1):
    inputs are clamped there, fx_sat_add clamps every sum (|a + b| <= 2^63 - 2
    before clamping), fx_shl_sat checks |x| <= SAT >> k before forming x 2^k.
  * fx_mul_q31(c, s), |c| < 2^31 (every table entry), |s| <= 2^62: the partial
    products c hi (|hi| <= 2^30) and c lo (0 <= lo < 2^32) stay below 2^61 and
    2^63 - 2^32; the result is round(c s / 2^31) exactly, as the engine's
    (no 128-bit type is needed).
  * No right shift of a negative value (implementation-defined, 6.5.7p5) and
    no left shift of a negative value (undefined, 6.5.7p4): fx_asr floors
    through uint64_t, fx_shl_sat multiplies.
  * ref_um, pos_um * 2^32 is within [-2^63, 2^63 - 2^32] (exact), then clamped.
  * uV out: |u| <= u_max (Q40) <= 10 2^40, times 15625 < 2^58.
So a value too large for its format sticks at the rail with the right sign,
exactly as in the engine; nothing wraps.

Integer only: no float or double anywhere (the tests compile it with
-mgeneral-regs-only and scan the preprocessed text); no dynamic memory, no
libc: only <stdint.h>. On a 32-bit core the compiler builds the 64-bit
multiplies and shifts from its support library (e.g. __aeabi_lmul on a
Cortex-M0), and may turn the zeroing loops into memset: both belong to every
C toolchain's freestanding support."""


def _verdict(report: RangeReport) -> list[str]:
    over = [n.name for n in report.saturating if not n.rail]
    lines = []
    if over:
        lines += ["These bounded nodes can exceed the rail near the edge of the range (they",
                  "then saturate, never wrap): " + ", ".join(over) + "."]
    else:
        lines += ["Every bounded node stays below the rail (headroom > 0 bits)."]
    if any(n.rail for n in report.nodes):
        lines += ["A node marked 'rail' is a pure integrator (pole exactly at z = 1): no",
                  "finite bound exists; it saturates and holds at the rail (never wraps),",
                  "and the anti-windup holds it while the valve is saturated. The nodes",
                  "after it are bounded from the rail value itself."]
    return lines


def render_comment(fx: FxController, report: RangeReport, title: str, origin: str) -> str:
    """The ``/* ... */`` block that opens ``ctl_fx.c``."""
    lines = [
        f"ctl_fx.c: {title}",
        f"Exported by `gcs export c` from {origin}. Generated: do not edit, export again.",
        "",
        "One tick (call every 1 ms), as the firmware's engine (firmware_sim/engine.py):",
        "  r = ref_um 2^32, y = pos_um 2^32              (um Q32, clamped to +-SAT)",
        "  r_f = F(r)                                     prefilter",
        "  e_r = r_f - y;  e_syn = g_s r_f;  e_c = e_r + e_syn   (saturating adds)",
        "  u = C(e_c)                                     controller, V Q40",
        "  anti-windup (conditional integration): if |u| > u_max and e_c != 0 has the",
        "    sign of u, the integrating branch's states are put back to the last tick's",
        f"  u = clamp(u, +-u_max), u_max = {_g(fx.u_max_v)} V; returned as "
        "round(u 10^6 / 2^40) uV (half up)",
        "",
        "Continuous design",
        *("  " + s for s in continuous_text(fx)),
        "",
        "Discretisation: Tustin, s = 2 fs (z - 1)/(z + 1), fs = 1000 Hz (T = 1 ms),",
        "  no prewarp; real poles in first-order sections, complex pairs in biquads;",
        "  each section's numerator scaled by a power of two to peak gain <= 1, the",
        "  rest in the branch gain (firmware_sim/control/discretize.py). s = 0 maps",
        "  exactly to z = 1.",
        "",
        "Number formats (int64 unless said):",
        "  position, r, r_f, y, e_r, e_syn, e_c   um Q32 (1 um = 2^32), rail +-2^30 um",
        "  u, branch outputs                       V Q40 (1 V = 2^40), rail +-2^22 V",
        "  coefficients q (int32)                  Q31 mantissa, value q 2^(shift-31)",
        "  gains (int32 m, int e)                  m 2^(e-31), |m| in [2^30, 2^31)",
        "  section: acc = b0 x + b1 x1 + b2 x2 + na1 y1 + na2 y2 (each product",
        "    rounded, half up), y = acc 2^shift (saturating); na = -a",
        "Sections and gains:",
        *_format_table(fx.prefilter, "prefilter", "um Q32"),
        *_format_table(fx.controller, "controller", "V Q40"),
        f"  synthetic-error gain: m 2^(e-31) = {fx.es_m} 2^({fx.es_e}-31) = "
        f"{_g(fx.es_m * 2.0 ** (fx.es_e - 31))}",
        "",
        f"Worst-case ranges for |ref_um|, |pos_um| <= {report.in_max_um} "
        f"(+-{report.in_max_um / 1e6:g} m; the stroke is +-0.305 m), in LSB of",
        f"each node's format, rail SAT = 2^62 - 1 = {SAT}. Derived from the",
        "coefficients: per section |y| <= ||h||_1 X + ||g||_1 2^shift t/2 (h, g",
        "impulse responses of the quantised section and of its recursion, t the",
        "rounded products), |acc| <= sum |c_j| |operand_j| + t/2, chained node by",
        "node (ground_station/export/bounds.py states the derivation):",
        *_range_table(report),
        *_verdict(report),
        "",
        *_DEFINED.splitlines(),
    ]
    for line in lines:
        if "*/" in line:
            raise ValueError(f"comment text would close the C comment: {line!r}")
    return "/*\n" + "\n".join((" * " + s).rstrip() for s in lines) + "\n */\n"

