"""The per-sample solve shared by every simulation mode, compiled with numba.

One loop walks the samples in order and, at each one, evaluates the model's
tables at the *actual* state (SOC, temperature, current), finds the current
(given, from a power target, or from a voltage target), and carries the
states forward with the discretisation of :mod:`cyclerkit.cell.simulate`.
The electro-thermal coupling, the hysteresis state and the current-dependent
resistances therefore need no fixed point over the trajectory: the loop is
the model equations, sample by sample.

The lookup is :meth:`CellModel.lookup` evaluated scalar by scalar (same
brackets and weights): SOC and temperature linear, clamped at the grid ends;
``ln R`` linear in ``1/T`` between table rows, Arrhenius beyond them where an
activation energy is given.  Two things make it cheap without changing the
result beyond rounding: the SOC and temperature brackets are found by
walking from the previous sample's bracket, and ``exp``/``log`` are
continued from their last exact value by a short series while their
argument stays within :data:`_NEAR` of it (truncation error < 1e-17
relative, below double rounding; every series step starts from an exact
value, so nothing accumulates).

Speed (issue 11): the state of each RC pair (its voltage, table values and
continuation values) lives in scalars, not in small arrays, for up to
:data:`MAX_RC` pairs: LLVM keeps scalars in registers, while small arrays
are reloaded after every store to an output array that might alias them.
The per-sample helpers take values, never arrays (a call with arrays that
is not inlined costs a reference-count round trip per array), and the two
that LLVM would not inline are inlined in numba's IR.  The series are
evaluated by Estrin's scheme: the temperature feeds back through the
resistances' exp into the heat, a chain the loop waits for every sample.
The loop stores only the states and the voltage (the OCV, R0 and heat are
functions of them, evaluated when asked for: :func:`cyclerkit.cell.simulate.derived`).
Records of :data:`SPECIALISE_FROM` samples or more run a copy of the loop
compiled for their configuration (:func:`spec`: mode, RC pairs and flags as
compile-time constants), about 15 % faster than the generic loop that
serves every configuration; shorter records run the generic one, so that
many small simulations (tests, schedule emulation) compile once.

On the issue 11 benchmark (reference NMC cell, 2 RC, 5 temperatures, Ea,
hysteresis, thermal; 1e6 samples; loaded 2-core machine) the loop went from
~105 ms to ~72 ms with its outputs allocated beforehand; a call of
:func:`~cyclerkit.cell.simulate` takes ~20 ms more, most of it the first
touch of the 48 MB of output arrays.

numba is imported with this module, which the simulators import on their
first call (importing the cell wing stays cheap).  Each loop is compiled once
per machine and then loaded from numba's on-disk cache (``cache=True``); set
``NUMBA_DISABLE_JIT=1`` to step through it as plain Python (which is also
what runs, slowly and with a warning, where numba is not installed).
"""
from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; a platform it does not support yet
    numba = None
    logging.getLogger("cyclerkit").warning(
        "numba is not installed: cell simulations run as plain Python, about 100x slower "
        "(pip install numba)")

#: simulation modes of :func:`_loop`
CURRENT, POWER, VOLTAGE = 0, 1, 2
#: RC pairs the loop carries (CellModel allows no more)
MAX_RC = 3
#: fixed-point passes for the current-dependent R0 inside one sample
_CD_ITERATIONS = 60
#: |argument change| below which exp and log are continued by a series
_NEAR = 1e-3
#: |relative change| of a log's argument below which its first-order term is exact to rounding
_TINY = 2.0 ** -26

# error_model="numpy": no zero-division checks (every divisor is a validated
# positive table value or a non-zero sum); contract: fused multiply-adds,
# which only round less
_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
# the exp/log helpers are inlined by LLVM; the two table helpers, which LLVM
# leaves as calls (a call spills every live float register and returns its
# tuple through memory), are inlined in numba's IR (_inl), which costs
# compilation time, so only there
_jit = numba.njit(**_OPTIONS) if numba is not None else (lambda f: f)
_inl = numba.njit(inline="always", **_OPTIONS) if numba is not None else (lambda f: f)


@_jit
def _exp_near(z, x0, e0):
    """(exp(z), x0, e0): continued from the last exact value e0 = exp(x0)
    while z is within :data:`_NEAR` of x0, else exact (and the new x0, e0)."""
    d = z - x0
    if d == 0.0:
        # the same argument again (a held current and time step, a rest): exp(x0) itself
        return e0, x0, e0
    if -_NEAR < d < _NEAR:
        # Estrin's scheme: three multiply-adds deep instead of Horner's five (the loop
        # waits for this result: the temperature feeds back through the resistances)
        d2 = d * d
        return e0 * ((1.0 + d) + d2 * ((0.5 + d * (1.0 / 6.0)) + d2 * (1.0 / 24.0))), x0, e0
    v = math.exp(z)
    return v, z, v


@_jit
def _log_near(r, inv0, l0):
    """(log(r), inv0, l0) for r > 0: continued from the last exact value
    l0 = log(1/inv0) while r is within a relative :data:`_NEAR` of it
    (log1p series), else exact (and the new inv0, l0)."""
    u = r * inv0 - 1.0
    if -_TINY < u < _TINY:
        # u^2/2 < 2^-53: below rounding (a ratio that does not move with SOC, as
        # for tables that scale with temperature as a whole)
        return l0 + u, inv0, l0
    if -_NEAR < u < _NEAR:
        u2 = u * u
        return l0 + (u * (1.0 - 0.5 * u) + (u2 * u) * ((1.0 / 3.0 - 0.25 * u) + 0.2 * u2)), inv0, l0
    v = math.log(r)
    return v, 1.0 / r, v


@_inl
def _lerp(a, b, c, d, ws, wl, multi_t):
    """A table at the sample's bracket from its four corners (a, b: the
    lower temperature row at the SOC bracket; c, d: the upper one): linear
    in SOC, then in temperature.  (The helpers take values, not the tables:
    a call with arrays that LLVM does not inline costs a reference-count
    round trip per array.)"""
    lo = (b - a) * ws + a
    if multi_t:
        hi = (d - c) * ws + c
        lo = lo + (hi - lo) * wl
    return lo


@_inl
def _resistance(a, b, c, d, ws, wg, multi_t, ea_extra, has_ea, li, lv, ex, ev):
    """A resistance from its four table corners (as :func:`_lerp`): linear
    in SOC on each table row, ln R linear in 1/T between rows, Arrhenius
    beyond them (*ea_extra* = Ea/R x the 1/T beyond the range); with the
    continuation states of its log (li, lv) and exp (ex, ev)."""
    lo = (b - a) * ws + a
    if multi_t:
        hi = (d - c) * ws + c
        g, li, lv = _log_near(hi / lo, li, lv)
        expo = g * wg
        if has_ea:
            expo += ea_extra
        f, ex, ev = _exp_near(expo, ex, ev)
        lo = lo * f
    elif has_ea:
        f, ex, ev = _exp_near(ea_extra, ex, ev)
        lo = lo * f
    return lo, li, lv, ex, ev


@_jit
def _factor(e, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab):
    """Current-dependence factor of element *e* at |I| = *c_rate* (C) and the
    sample's SOC/temperature bracket: linear in C-rate (clamped), then in SOC
    and temperature like the tables."""
    m = cd_n[e]
    kk = 0
    w = 0.0
    if c_rate >= cd_axis[e, m - 1]:
        kk = m - 2
        w = 1.0
    elif c_rate > cd_axis[e, 0]:
        while cd_axis[e, kk + 1] <= c_rate:
            kk += 1
        w = (c_rate - cd_axis[e, kk]) / (cd_axis[e, kk + 1] - cd_axis[e, kk])
    out = 0.0
    for side in range(2):
        col = kk + side
        a = cd_tab[e, col, base]
        lo = (cd_tab[e, col, base + 1] - a) * ws + a
        if multi_t:
            b = cd_tab[e, col, base + nsp]
            hi = (cd_tab[e, col, base + nsp + 1] - b) * ws + b
            lo = lo + (hi - lo) * wl
        out += lo * (w if side else 1.0 - w)
    return out


def _val(item):
    """An item of :func:`spec`: its length if a tuple, else itself."""
    return len(item) if isinstance(item, tuple) else item


if numba is not None:
    from numba.core import types as _types
    from numba.extending import overload

    @overload(_val)
    def _val_compiled(item):
        if isinstance(item, _types.BaseTuple):
            size = len(item)
            return lambda item: size
        return lambda item: item


@_jit
def _loop(spec, time, x, ta, s0, T0, h0, v0,
          sp, s_lo, s_hi, tp, t_lo, t_hi, xp, kelvin,
          tau_tab, r_tab, ocv_tab, ea_r,
          cd_n, cd_axis, cd_tab, inv_cap,
          q, eta, hk, rt, inv_tc,
          i_lo, i_hi, vmin, vmax,
          cur, volt, soc, temp, hyst, vrc, f_cur, f_volt, f_pow):
    """Simulate *n* samples in place into the output arrays (see module docstring).

    *mode* is :data:`CURRENT` (``x`` = cell current, A), :data:`POWER`
    (``x`` = cell power, W) or :data:`VOLTAGE` (``x`` = terminal voltage, V);
    sample k is held over ``time[k]..time[k + 1]`` (s); ``ta`` is the
    ambient (degC) per sample, or one value for all.  Currents and
    powers > 0 charge.  Returns nothing; the output arrays have length n
    (``vrc``: (n_rc, n)), except those the mode does not fill: ``cur`` and
    the limit flags in current mode.  At most :data:`MAX_RC` RC pairs.
    The OCV, R0 and heat used at each sample are not stored: they are
    functions of the stored states (:func:`cyclerkit.cell.simulate.derived`),
    and three more outputs cost ~15 % of the loop's time (stores and the
    first touch of 24 MB per 1e6 samples).

    The state of each RC pair (voltage, table values, continuation values
    of its exp/log) lives in scalars, not in small arrays: LLVM keeps them
    in registers only if no store to an output array may alias them.
    """
    # the configuration (see spec()); as compile-time constants, LLVM drops every
    # branch the run does not take and keeps the rest of the loop in registers
    mode = _val(spec[0])
    nrc = _val(spec[1])
    multi_t = _val(spec[2]) > 0
    has_ea = _val(spec[3]) > 0
    use_h = _val(spec[4]) > 0
    thermal_on = _val(spec[5]) > 0
    follow_ambient = _val(spec[6]) > 0
    cd_present = _val(spec[7]) > 0
    n = x.size
    ta_step = 1 if ta.size > 1 else 0
    nsp = sp.size
    unsp = np.uint64(nsp)
    one = np.uint64(1)
    ntp = tp.size
    cd_any = False
    if cd_present:
        for e in range(cd_n.size):
            if cd_n[e] > 0:
                cd_any = True
    cd0 = cd_present and cd_n[0] > 0
    # per pair c (1..3): voltage, table tau and R, tau and R at the current, Ea/R
    v1 = v0[0] if nrc > 0 else 0.0
    v2 = v0[1] if nrc > 1 else 0.0
    v3 = v0[2] if nrc > 2 else 0.0
    ea0 = ea_r[0]
    ea1 = ea_r[1] if nrc > 0 else 0.0
    ea2 = ea_r[2] if nrc > 1 else 0.0
    ea3 = ea_r[3] if nrc > 2 else 0.0
    # the pairs' resistance elements, typed as plain integers: a literal argument would
    # compile a specialisation of _factor per element
    er1, er2, er3 = np.int64(1), np.int64(2), np.int64(3)
    cd1 = nrc > 0 and cd_n[1] > 0
    cd2 = nrc > 1 and cd_n[2] > 0
    cd3 = nrc > 2 and cd_n[3] > 0
    ct1 = nrc > 0 and cd_n[nrc + 1] > 0
    ct2 = nrc > 1 and cd_n[nrc + 2] > 0
    ct3 = nrc > 2 and cd_n[nrc + 3] > 0
    t1 = t2 = t3 = 1.0
    rb1 = rb2 = rb3 = 1.0
    rk1 = rk2 = rk3 = 1.0
    # continuation states (see _exp_near, _log_near), NaN: none yet: per
    # resistance element its log ratio (lN) and its exp (eN), per pair its
    # decay (dN), the hysteresis decay (eh)
    nan = math.nan
    l0i = l1i = l2i = l3i = nan
    l0v = l1v = l2v = l3v = 0.0
    e0x = e1x = e2x = e3x = nan
    e0v = e1v = e2v = e3v = 0.0
    d1x = d2x = d3x = nan
    d1v = d2v = d3v = 0.0
    ehx = nan
    ehv = 0.0
    s = s0
    T = T0
    h = h0
    i_s = -1
    inv_ws = 0.0
    j = -1
    inv_wt = 0.0
    inv_wx = 0.0
    wl = 0.0
    wg = 0.0
    extra = 0.0
    t_seen = math.nan
    d_seen = math.nan
    a_t = 1.0
    for k in range(n):
        # ---------------------------------------------------------- lookup
        sc = min(max(s, s_lo), s_hi)
        i_new = max(i_s, 0)
        while i_new < nsp - 2 and sp[i_new + 1] <= sc:
            i_new += 1
        while i_new > 0 and sp[i_new] > sc:
            i_new -= 1
        if i_new != i_s:
            i_s = i_new
            inv_ws = 1.0 / (sp[i_s + 1] - sp[i_s])
        ws = (sc - sp[i_s]) * inv_ws
        if T != t_seen:
            t_seen = T
            if multi_t:
                tc = min(max(T, t_lo), t_hi)
                j_new = max(j, 0)
                while j_new < ntp - 2 and tp[j_new + 1] <= tc:
                    j_new += 1
                while j_new > 0 and tp[j_new] > tc:
                    j_new -= 1
                if j_new != j:
                    j = j_new
                    inv_wt = 1.0 / (tp[j + 1] - tp[j])
                    inv_wx = 1.0 / (xp[j + 1] - xp[j])
                wl = (tc - tp[j]) * inv_wt
                xc = 1.0 / (tc + kelvin)
                wg = (xc - xp[j]) * inv_wx
                extra = 0.0 if tc == T else 1.0 / (T + kelvin) - xc
            else:
                j = 0
                extra = 1.0 / (T + kelvin) - xp[0]
        base = j * nsp + i_s if multi_t else i_s
        # the bracket's four corners, unsigned: no negative-index wraparound per table read
        # (the tables have >= 2 temperature rows; the upper one unused with one temperature)
        c0 = np.uint64(base)
        c1 = c0 + one
        c2 = c0 + unsp
        c3 = c2 + one
        r0b, l0i, l0v, e0x, e0v = _resistance(r_tab[0, c0], r_tab[0, c1], r_tab[0, c2], r_tab[0, c3],
                                              ws, wg, multi_t, ea0 * extra, has_ea,
                                              l0i, l0v, e0x, e0v)
        if nrc > 0:
            t1 = _lerp(tau_tab[0, c0], tau_tab[0, c1], tau_tab[0, c2], tau_tab[0, c3], ws, wl, multi_t)
            rb1, l1i, l1v, e1x, e1v = _resistance(r_tab[1, c0], r_tab[1, c1], r_tab[1, c2], r_tab[1, c3],
                                                  ws, wg, multi_t, ea1 * extra, has_ea,
                                                  l1i, l1v, e1x, e1v)
            rk1 = rb1
        if nrc > 1:
            t2 = _lerp(tau_tab[1, c0], tau_tab[1, c1], tau_tab[1, c2], tau_tab[1, c3], ws, wl, multi_t)
            rb2, l2i, l2v, e2x, e2v = _resistance(r_tab[2, c0], r_tab[2, c1], r_tab[2, c2], r_tab[2, c3],
                                                  ws, wg, multi_t, ea2 * extra, has_ea,
                                                  l2i, l2v, e2x, e2v)
            rk2 = rb2
        if nrc > 2:
            t3 = _lerp(tau_tab[2, c0], tau_tab[2, c1], tau_tab[2, c2], tau_tab[2, c3], ws, wl, multi_t)
            rb3, l3i, l3v, e3x, e3v = _resistance(r_tab[3, c0], r_tab[3, c1], r_tab[3, c2], r_tab[3, c3],
                                                  ws, wg, multi_t, ea3 * extra, has_ea,
                                                  l3i, l3v, e3x, e3v)
            rk3 = rb3
        em = _lerp(ocv_tab[0, c0], ocv_tab[0, c1], ocv_tab[0, c2], ocv_tab[0, c3], ws, wl, multi_t)
        if use_h and h != 0.0:
            row = 1 if h > 0.0 else 2
            eb = _lerp(ocv_tab[row, c0], ocv_tab[row, c1], ocv_tab[row, c2], ocv_tab[row, c3], ws, wl, multi_t)
            em = em + h * (eb - em) if h > 0.0 else em + h * (em - eb)
        e_th = em - (v1 + v2 + v3)
        # ---------------------------------------------------------- current
        if mode == CURRENT:
            i = x[k]
            r0 = r0b * _factor(0, abs(i) * inv_cap, base, ws, wl, multi_t, nsp, cd_n, cd_axis,
                               cd_tab) if cd0 else r0b
        else:
            target = x[k]
            r0 = r0b
            i = 0.0
            power_lim = False
            for _ in range(_CD_ITERATIONS if cd0 else 1):
                if mode == VOLTAGE:
                    i_new = (target - e_th) / r0
                    power_lim = False
                else:
                    disc = e_th * e_th + 4.0 * r0 * target
                    if disc >= 0.0:
                        den = e_th + math.sqrt(disc)
                        i_new = 2.0 * target / den if den != 0.0 else 0.0
                        power_lim = False
                    else:
                        i_new = -e_th / (2.0 * r0)
                        power_lim = True
                done = abs(i_new - i) <= 1e-13 * abs(i_new)
                i = i_new
                r0 = r0b * _factor(0, abs(i) * inv_cap, base, ws, wl, multi_t, nsp, cd_n, cd_axis,
                                   cd_tab) if cd0 else r0b
                if done:
                    break
            f_pow[k] = power_lim
            if i > i_hi:
                i = i_hi
                f_cur[k] = True
            elif i < i_lo:
                i = i_lo
                f_cur[k] = True
            r0 = r0b * _factor(0, abs(i) * inv_cap, base, ws, wl, multi_t, nsp, cd_n, cd_axis,
                               cd_tab) if cd0 else r0b
            if mode == POWER:
                # never reverse the current to respect a limit: clip to 0 at most
                v_t = e_th + i * r0
                lim = vmin if (v_t < vmin and i < 0.0) else vmax if (v_t > vmax and i > 0.0) else math.nan
                if lim == lim:
                    f_volt[k] = True
                    if (lim < e_th) if i < 0.0 else (lim > e_th):
                        for _ in range(_CD_ITERATIONS if cd0 else 1):
                            i_new = (lim - e_th) / r0
                            done = abs(i_new - i) <= 1e-13 * abs(i_new)
                            i = i_new
                            r0 = r0b * _factor(0, abs(i) * inv_cap, base, ws, wl, multi_t, nsp, cd_n, cd_axis,
                                               cd_tab) if cd0 else r0b
                            if done:
                                break
                    else:
                        i = 0.0
                        r0 = r0b
        if cd_any:
            c_rate = abs(i) * inv_cap
            if cd1:
                rk1 = rb1 * _factor(er1, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
            if cd2:
                rk2 = rb2 * _factor(er2, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
            if cd3:
                rk3 = rb3 * _factor(er3, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
            # the pairs' time constants at this current (elements nrc+1.. of the cd tables)
            if ct1:
                t1 *= _factor(nrc + 1, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
            if ct2:
                t2 *= _factor(nrc + 2, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
            if ct3:
                t3 *= _factor(nrc + 3, c_rate, base, ws, wl, multi_t, nsp, cd_n, cd_axis, cd_tab)
        # ---------------------------------------------------------- outputs
        q_heat = i * i * r0
        if nrc > 0:
            q_heat += v1 * v1 / rk1
            vrc[0, k] = v1
        if nrc > 1:
            q_heat += v2 * v2 / rk2
            vrc[1, k] = v2
        if nrc > 2:
            q_heat += v3 * v3 / rk3
            vrc[2, k] = v3
        volt[k] = e_th + i * r0
        soc[k] = s
        temp[k] = T
        hyst[k] = h
        if mode != CURRENT:
            cur[k] = i
        if k + 1 == n:
            break
        # ---------------------------------------------------------- states
        d = time[k + 1] - time[k]
        if nrc > 0:
            a, d1x, d1v = _exp_near(-d / t1, d1x, d1v)
            v1 = v1 * a - rk1 * (1.0 - a) * i
        if nrc > 1:
            a, d2x, d2v = _exp_near(-d / t2, d2x, d2v)
            v2 = v2 * a - rk2 * (1.0 - a) * i
        if nrc > 2:
            a, d3x, d3v = _exp_near(-d / t3, d3x, d3v)
            v3 = v3 * a - rk3 * (1.0 - a) * i
        dq = eta * i * d if i > 0.0 else i * d
        s += dq / q
        if use_h and i != 0.0:
            sgn = 1.0 if i > 0.0 else -1.0
            if hk > 0.0:
                a, ehx, ehv = _exp_near(-abs(dq) * hk, ehx, ehv)
                h = sgn + (h - sgn) * a
            else:
                h = sgn
        if thermal_on:
            if d != d_seen:
                d_seen = d
                a_t = math.exp(-d * inv_tc)
            tgt = ta[k * ta_step] + rt * q_heat
            T = tgt + (T - tgt) * a_t
        elif follow_ambient:
            T = ta[(k + 1) * ta_step]


#: records of at least this many samples run a loop compiled for their configuration (see spec())
SPECIALISE_FROM = 1 << 16


def spec(mode: int, n_rc: int, multi_t: bool, has_ea: bool, current_dependence: bool, use_h: bool,
         thermal_on: bool, follow_ambient: bool, *, constant: bool) -> tuple:
    """The run's configuration as :func:`_loop` takes it: mode, RC pairs,
    then 0/1 flags.

    With *constant*, each item is a tuple whose *length* is its value: numba
    compiles a loop per distinct argument type and a tuple's length is part
    of its type, so the configuration becomes constants of that loop (about
    15 % faster than testing the flags at run time, which keeps every
    configuration's values alive at once, but each configuration is
    compiled on its first use, some seconds, then cached).  Otherwise plain
    integers: one loop, compiled once, serves every configuration.
    :func:`run` takes the constant form for records of
    :data:`SPECIALISE_FROM` samples or more, where the gain repays the
    compilation."""
    items = (mode, n_rc, multi_t, has_ea, use_h, thermal_on, follow_ambient, current_dependence)
    if constant:
        return tuple((0,) * int(v) for v in items)
    return tuple(int(v) for v in items)


def run(model: Any, mode: int, time_s: np.ndarray, x: np.ndarray, ta: np.ndarray, *, soc0: float, T0: float,
        h0: float, v0: np.ndarray, use_h: bool, thermal_on: bool, follow_ambient: bool,
        i_lo: float = -math.inf, i_hi: float = math.inf, vmin: float = -math.inf,
        vmax: float = math.inf) -> dict[str, np.ndarray]:
    """Run the loop on *model* (a :class:`~cyclerkit.cell.model.CellModel`);
    returns the output arrays by name: ``voltage``, ``soc``, ``temperature``,
    ``h``, ``v_rc`` and, in power and voltage mode, ``current``,
    ``current_limited``, ``voltage_limited``, ``power_limited``."""
    if model.n_rc > MAX_RC:  # pragma: no cover - CellModel refuses more
        raise ValueError(f"the kernel carries at most {MAX_RC} RC pairs, got {model.n_rc}")
    n = x.size
    out = {name: np.empty(n) for name in ("voltage", "soc", "temperature", "h")}
    out["v_rc"] = np.empty((model.n_rc, n))
    # only what the mode fills (see _loop) is allocated at full length
    driven = mode != CURRENT
    if driven:
        out["current"] = np.empty(n)
    for name in ("current_limited", "voltage_limited", "power_limited"):
        out[name] = np.zeros(n if driven else 0, dtype=np.bool_)
    unused = np.empty(0)
    q = model.capacity_Ah * 3600.0
    hscale = model.hysteresis_soc_scale
    rt = model.thermal_resistance_K_per_W or 0.0
    inv_tc = 1.0 / (rt * model.heat_capacity_J_per_K) if thermal_on else 0.0
    c = np.ascontiguousarray
    flags = spec(int(mode), model.n_rc, *model._kernel_flags, bool(use_h), bool(thermal_on), bool(follow_ambient),
                 constant=n >= SPECIALISE_FROM)
    _loop(flags, c(time_s, dtype=float), c(x, dtype=float), c(ta, dtype=float), float(soc0), float(T0), float(h0),
          c(v0, dtype=float), *model._kernel_tables, q, float(model.coulombic_efficiency),
          1.0 / (q * hscale) if hscale > 0 else 0.0, float(rt), float(inv_tc),
          float(i_lo), float(i_hi), float(vmin), float(vmax),
          out.get("current", unused), out["voltage"], out["soc"], out["temperature"], out["h"], out["v_rc"],
          out["current_limited"], out["voltage_limited"], out["power_limited"])
    if not driven:
        out["current"] = x
    return out
