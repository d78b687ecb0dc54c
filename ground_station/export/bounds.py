"""Worst-case ranges of every node of the integer controller, from its coefficients.

The proof that nothing overflows has two parts.

1. **No int64 ever wraps, for any input** (structural; the C comment block
   repeats it): every stored value is within ``+-SAT = +-(2^62 - 1)``; the
   multiply's partial products stay below 2^63 for ``|c| < 2^31`` and
   ``|s| <= 2^62``; a saturating add of two values within ``+-SAT`` is at most
   ``2^63 - 2``; a left shift is checked against ``SAT >> k`` first.
2. **Within the documented input range nothing reaches the rail** except the
   pure integrators (a pole exactly on z = 1, PID and QFT): this module derives
   the bound. A section computes (``c_j = q_j 2^-31``, ``k`` its post shift)::

       y[n] = 2^k (c0 x[n] + c1 x[n-1] + c2 x[n-2] + c3 y[n-1] + c4 y[n-2] + eps[n])

   with ``|eps| <= t/2`` (``t`` = 3 or 5 products, each rounded to nearest).
   While no node saturates this is linear: ``y = H x + G (2^k eps)`` with
   ``G = 1 / (1 - 2^k c3 z^-1 - 2^k c4 z^-2)`` and ``H = 2^k (c0 + c1 z^-1 + c2 z^-2) G``,
   so ``|y| <= ||h||_1 X + ||g||_1 2^k t / 2`` for ``|x| <= X`` (the l1 norm of
   the impulse response is the exact worst-case gain of a linear filter for
   bounded inputs). The accumulator, after any number of its additions, is
   bounded by ``sum_j |c_j| |s_j| + t/2``. A branch gain ``m 2^(e-31)`` then
   adds its rounding. The bounds are chained node by node from
   ``|ref_um|, |pos_um| <= in_max_um``.

First-order sections (every real pole) have closed forms, computed in exact
rational arithmetic: ``h[0] = b0``, ``h[n] = (b1 + p b0) p^(n-1)``, so
``||h||_1 = |b0| + |b1 + p b0| / (1 - |p|)`` and ``||g||_1 = 1 / (1 - |p|)``.
Biquads (complex pole pairs, QFT) sum the impulse response until the
partial-fraction tail ``sum_i |r_i| |p_i|^N / (1 - |p_i|)`` is below 1e-15 of
the sum, which is added, and the result is raised by 1e-9 relative for the
float64 rounding of the sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ground_station.export.tables import Branch, Cascade, FxController, Section

__all__ = ["SAT", "NodeBound", "RangeReport", "section_norms", "worst_case"]

#: The rail of every stored value (firmware_sim.control.fixedpoint.SAT).
SAT = (1 << 62) - 1
_Q31 = Fraction(1, 1 << 31)
#: LSB per um (Q32) and per V (Q40)
POS_LSB = 2**32
VOLT_LSB = 2**40


@dataclass(frozen=True)
class NodeBound:
    """The worst case of one node.

    Attributes
    ----------
    name : str
        Where it is (``prefilter s0``, ``controller b1 s2``, ``controller b1 gain``, ``e_c``...).
    fmt : str
        ``um Q32`` or ``V Q40``.
    acc : float
        Largest |partial sum| of the node's accumulator, LSB (0 where it has none).
    out : float
        Largest |output|, LSB (``SAT`` where it is a saturating integrator).
    rail : bool
        True where no finite bound holds (integrator): the value holds at the rail.
    ticks_to_rail : float
        For an integrator: ticks at the largest input before it can reach the rail.
    """

    name: str
    fmt: str
    acc: float
    out: float
    rail: bool = False
    ticks_to_rail: float = math.inf

    @property
    def headroom_bits(self) -> float:
        """``log2(SAT / max(acc, out))``: bits left below the rail."""
        worst = max(self.acc, self.out, 1.0)
        return math.log2(SAT / worst)


@dataclass(frozen=True)
class RangeReport:
    """All node bounds for ``|ref_um|, |pos_um| <= in_max_um``."""

    in_max_um: int
    nodes: tuple[NodeBound, ...]

    @property
    def saturating(self) -> tuple[NodeBound, ...]:
        """Nodes that may reach the rail (integrators, or a bound over SAT)."""
        return tuple(n for n in self.nodes if n.rail or max(n.acc, n.out) > SAT)

    def node(self, name: str) -> NodeBound:
        """The node called ``name``."""
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(f"no node {name!r}; nodes: {[n.name for n in self.nodes]}")


def _coefs(sec: Section) -> tuple[list[Fraction], int]:
    return [Fraction(q) * _Q31 for q in sec.q], sec.shift


def _first_order(sec: Section) -> tuple[float, float]:
    c, k = _coefs(sec)
    s = 1 << k
    b0, b1, p = s * c[0], s * c[1], s * c[3]
    if abs(p) >= 1:
        return math.inf, math.inf
    g1 = 1 / (1 - abs(p))
    h1 = abs(b0) + abs(b1 + p * b0) * g1
    return _up(h1), _up(g1)


def _up(x: Fraction) -> float:
    """A float not below the rational ``x``."""
    f = float(x)
    return f if Fraction(f) >= x else math.nextafter(f, math.inf)


def _second_order(sec: Section) -> tuple[float, float]:
    c, k = _coefs(sec)
    s = float(1 << k)
    b = [s * float(v) for v in c[:3]]
    a1, a2 = s * float(c[3]), s * float(c[4])
    poles = np.roots([1.0, -a1, -a2])
    rho = float(np.max(np.abs(poles)))
    if rho >= 1.0:
        return math.inf, math.inf
    if abs(poles[0] - poles[1]) < 1e-6:
        # (near-)double pole: the product of two first-order l1 norms bounds g
        g1 = 1.0 / ((1.0 - abs(poles[0])) * (1.0 - abs(poles[1])))
        return sum(abs(v) for v in b) * g1 * (1 + 1e-9), g1 * (1 + 1e-9)
    # g[n] = r0 p0^n + r1 p1^n (n >= 0), r_i = p_i / (p_i - p_j)
    r = [poles[0] / (poles[0] - poles[1]), poles[1] / (poles[1] - poles[0])]

    def tail(n: int) -> float:  # bound of sum_{m >= n} |g[m]|
        return sum(abs(ri) * abs(pi) ** max(n, 0) / (1 - abs(pi))
                   for ri, pi in zip(r, poles, strict=True))

    g1 = g2 = 0.0  # g[n-1], g[n-2]
    g_sum = h_sum = 0.0
    n = 0
    while n < 5 or tail(n - 2) > 1e-15 * g_sum:
        g = (1.0 if n == 0 else 0.0) + a1 * g1 + a2 * g2
        h_sum += abs(b[0] * g + b[1] * g1 + b[2] * g2)
        g_sum += abs(g)
        g1, g2 = g, g1
        n += 1
    tail_g, tail_h = tail(n), sum(abs(v) for v in b) * tail(n - 2)
    return (h_sum + tail_h) * (1 + 1e-9), (g_sum + tail_g) * (1 + 1e-9)


def section_norms(sec: Section) -> tuple[float, float]:
    """``(||h||_1, ||g||_1)`` of a section (inf for a pole on or outside the unit circle)."""
    return _first_order(sec) if sec.order == 1 else _second_order(sec)


def _section(sec: Section, x_max: float, name: str, fmt: str) -> NodeBound:
    t = 3 if sec.order == 1 else 5
    h1, g1 = section_norms(sec)
    c = [abs(q) / 2**31 for q in sec.q]
    cx = c[0] + c[1] + (c[2] if sec.order == 2 else 0.0)
    cy = c[3] + (c[4] if sec.order == 2 else 0.0)
    if math.isinf(h1):
        # a pole on z = 1: y[n] = y[n-1] + 2^k (b-terms + eps): a saturating accumulator
        step = 2**sec.shift * (cx * x_max + t / 2)
        acc = cx * x_max + cy * SAT + t / 2
        return NodeBound(name, fmt, acc, SAT, rail=True, ticks_to_rail=SAT / step)
    y = h1 * x_max + g1 * 2**sec.shift * t / 2
    acc = cx * x_max + cy * min(y, SAT) + t / 2
    return NodeBound(name, fmt, acc, y)


def _gain(m: int, e: int, x_max: float) -> float:
    """Bound of ``shift_round(mul_q31(m, x), e)`` for ``|x| <= x_max``."""
    v = abs(m) / 2**31 * x_max + 0.5
    return v * 2.0**e if e >= 0 else v * 2.0**e + 0.5


def _cascade(cas: Cascade, x_max: float, who: str, out_fmt: str,
             nodes: list[NodeBound]) -> tuple[float, bool]:
    """Append the nodes of a cascade for input bound ``x_max``; returns (output bound, rail)."""
    total, rail = 0.0, False
    for bi, br in enumerate(cas.branches):
        v, brail = x_max, False
        for si in range(br.first, br.end):
            nb = _section(cas.sections[si], v, f"{who} b{bi} s{si - br.first}", "um Q32")
            nodes.append(nb)
            v, brail = min(nb.out, SAT), brail or nb.rail
        # after an integrator the bound starts from the rail value itself
        gb = _gain(br.m, br.e, SAT if brail else v)
        nodes.append(NodeBound(f"{who} b{bi} gain", out_fmt, 0.0, gb))
        total += min(gb, SAT)
        rail = rail or brail
    return total, rail


def worst_case(fx: FxController, in_max_um: int = 1_000_000) -> RangeReport:
    """Bounds of every node for ``|ref_um|, |pos_um| <= in_max_um`` (see the module docstring)."""
    if not 0 < in_max_um < 2**30:
        raise ValueError(f"in_max_um: expected 0 < um < 2^30 (the Q32 rail), got {in_max_um!r}")
    nodes: list[NodeBound] = []
    x0 = float(in_max_um) * POS_LSB
    rf, _ = _cascade(fx.prefilter, x0, "prefilter", "um Q32", nodes)
    nodes.append(NodeBound("r_f", "um Q32", 0.0, rf))
    er = rf + x0
    nodes.append(NodeBound("e_r", "um Q32", 0.0, er))
    es = _gain(fx.es_m, fx.es_e, min(rf, SAT)) if fx.es_m else 0.0
    nodes.append(NodeBound("e_syn", "um Q32", 0.0, es))
    ec = min(er + es, float(SAT))
    nodes.append(NodeBound("e_c", "um Q32", 0.0, er + es))
    u, _ = _cascade(fx.controller, ec, "controller", "V Q40", nodes)
    nodes.append(NodeBound("u (before the valve clamp)", "V Q40", u, u))
    return RangeReport(int(in_max_um), tuple(nodes))


def describe_branch(br: Branch) -> str:
    """``m 2^(e-31)`` of a branch gain, and its value."""
    return f"{br.m} * 2^({br.e}-31) = {br.m * 2.0 ** (br.e - 31):.9g}"
