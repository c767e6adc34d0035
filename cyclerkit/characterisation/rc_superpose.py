"""The RC step-response superposition of :mod:`.rc_pulse_set`, by recursion over the current changes.

The voltage of one RC pair per ohm (:func:`rc_basis`, the basis of every pulse-set fit) after current changes ``dI_j`` at times ``t_j`` is::

    b(t) = sum_{t_j < t} dI_j (1 - exp(-(t - t_j) / tau))

Evaluated directly this is a (samples x changes) matrix of exponentials per time constant,
which is what a set with a few current steps (a pulse, a rest, a CC move) wants.  A set with
hundreds of changes (a CV decay or a dynamic profile held in 1 % steps, an open end into the
cut-off) makes that matrix the cost of the whole fit.  With ``S_m = sum_{j <= m} dI_j exp(-(t_m
- t_j) / tau)`` (the decayed sum at change ``m``, one pass over the changes: ``S_m = S_{m-1}
exp(-(t_m - t_{m-1}) / tau) + dI_m``) the same sum is ``b(t) = C_m - S_m exp(-(t - t_m) / tau)``
for ``t_m < t <= t_{m+1}`` (``C_m`` the cumulative current change): one exponential per sample
and per change instead of their product.  Its derivative in tau follows the same way with
``W_m = sum_{j <= m} dI_j (t_m - t_j) exp(-(t_m - t_j) / tau)``.
"""
from __future__ import annotations

import numpy as np

#: Up to this many current changes the (samples x changes) matrix is evaluated directly.
DIRECT_MAX_CHANGES = 32


class ChangeSuperposition:
    """``b(t)`` and ``db/dtau`` (module docstring) at fixed sorted times *t_eval* (s) for the
    sorted change times *t_change* (s) and current increments *d_current* (A)."""

    def __init__(self, t_eval: np.ndarray, t_change: np.ndarray, d_current: np.ndarray):
        t_eval = np.asarray(t_eval, float)
        self.t_change = np.asarray(t_change, float)
        self.d = np.asarray(d_current, float)
        # m: the last change before each sample (-1: none yet); samples at a change time get 0
        # from it either way (1 - exp(0)), so "before" is strict
        self.m = np.searchsorted(self.t_change, t_eval, side="left") - 1
        self.after = self.m >= 0
        mm = np.clip(self.m, 0, None)
        self.mm = mm
        self.since = np.where(self.after, t_eval - self.t_change[mm], 0.0)
        self.c = np.cumsum(self.d)[mm]
        self.gaps = np.diff(self.t_change).tolist()
        self.d_list = self.d.tolist()

    def _decayed(self, tau: float, with_w: bool):
        """S_m (and W_m) at every change."""
        n = len(self.d_list)
        s_out = np.empty(n)
        w_out = np.empty(n) if with_w else None
        s = w = 0.0
        e_gap = np.exp(-np.asarray(self.gaps) / tau).tolist()
        for j in range(n):
            if j:
                g, e = self.gaps[j - 1], e_gap[j - 1]
                if with_w:
                    w = e * (w + g * s)
                s = e * s
            s += self.d_list[j]
            s_out[j] = s
            if with_w:
                w_out[j] = w
        return s_out, w_out

    def value(self, tau: float) -> np.ndarray:
        """``b(t)`` per ohm (V/ohm) at the evaluation times."""
        s, _ = self._decayed(float(tau), False)
        out = self.c - s[self.mm] * np.exp(-self.since / tau)
        return np.where(self.after, out, 0.0)

    def dtau(self, tau: float) -> np.ndarray:
        """``d b / d tau`` per ohm (V/(ohm s))."""
        tau = float(tau)
        s, w = self._decayed(tau, True)
        out = -np.exp(-self.since / tau) * (w[self.mm] + self.since * s[self.mm]) / tau ** 2
        return np.where(self.after, out, 0.0)


def rc_basis(t_eval: np.ndarray, t_change: np.ndarray, d_current: np.ndarray, tau_s: float,
             lag: np.ndarray | None = None) -> np.ndarray:
    """``sum_j dI_j (1 - exp(-(t - t_j) / tau)) [t > t_j]``: the RC voltage per ohm (V/ohm).

    *lag* is ``max(t - t_j, 0)`` (:func:`change_lag`), precomputed for repeated calls, or for
    many changes their :class:`.rc_superpose.ChangeSuperposition` (:func:`_lags`)."""
    if isinstance(lag, ChangeSuperposition):
        return lag.value(tau_s)
    if lag is None:
        lag = change_lag(t_eval, t_change)
    return (-np.expm1(-lag / tau_s)) @ d_current


def change_lag(t_eval: np.ndarray, t_change: np.ndarray) -> np.ndarray:
    """Time since each current change, 0 before it (s), shape (len(t_eval), len(t_change))."""
    return np.maximum(t_eval[:, None] - t_change[None, :], 0.0)


def _lags(t_eval: np.ndarray, t_change: np.ndarray, d_current: np.ndarray):
    """:func:`change_lag` for a few current changes; for many (a CV decay, a dynamic profile)
    the recursion of :mod:`.rc_superpose`, which needs no (samples x changes) matrix."""
    if t_change.size <= DIRECT_MAX_CHANGES:
        return change_lag(t_eval, t_change)
    return ChangeSuperposition(t_eval, t_change, d_current)


def _rc_basis_dtau(lag: np.ndarray, d_current: np.ndarray, tau_s: float) -> np.ndarray:
    """d rc_basis / d tau (per ohm)."""
    if isinstance(lag, ChangeSuperposition):
        return lag.dtau(tau_s)
    return (-lag / tau_s ** 2 * np.exp(-lag / tau_s)) @ d_current
