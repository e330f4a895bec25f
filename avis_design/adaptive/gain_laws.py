"""Gain laws of the filtered-error adaptation (seed 000 eqs. 26-28), shared by the
simulation (:mod:`avis_design.adaptive.feaf`) and the runtime (:mod:`avis_design.runtime.adaptive`)
so that both run the same arithmetic (our code, numpy only).

One law serves one output row with ``n`` regressors psi (scaled, dimensionless).  The update
is ``W_row -= eps * g`` with the gain vector ``g = Gamma(k) psi(k)`` of :meth:`GainLaw.gain`:

* ``"nlms"``:   g = mu psi / (delta + psi.psi)                     (normalised LMS)
* ``"rls"``:    g = P psi / (lam + psi' P psi), P <- (P - g psi' P) / lam, with trace(P)
  capped at its initial value ``p0 n`` (anti-windup: forgetting inflates P in weakly
  excited directions);
* ``"kalman"``: random-walk weights, process noise q I, measurement noise r:
  P- = P + q I, g = P- psi / (r + psi' P- psi), P <- P- - g psi' P-.
"""

from __future__ import annotations

import numpy as np

LAWS = ("nlms", "rls", "kalman")


class GainLaw:
    """One row's gain law; :meth:`reset` restores P = p0 I."""

    def __init__(self, kind: str, n: int, *, mu: float, lam: float, p0: float, q: float, r: float, delta: float):
        if kind not in LAWS:
            raise ValueError(f"unknown gain law {kind!r}; choose from {LAWS}")
        for nm, v in (("mu", mu), ("p0", p0), ("r", r)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"gain-law parameter {nm} must be finite and positive, got {v!r}")
        if not 0 < lam <= 1:
            raise ValueError(f"RLS forgetting factor lam must be in (0, 1], got {lam!r}")
        if not (np.isfinite(q) and q >= 0):
            raise ValueError(f"Kalman process noise q must be >= 0, got {q!r}")
        self.kind, self.n, self.mu, self.lam, self.p0, self.q, self.r, self.delta = kind, n, mu, lam, p0, q, r, delta
        self.reset()

    def reset(self) -> None:
        self.P = self.p0 * np.eye(self.n)
        self.p_max = self.p0 * self.n

    def gain(self, psi: np.ndarray) -> np.ndarray:
        """The vector g(k) = Gamma(k) psi(k) (the update is W -= eps g^T)."""
        if self.kind == "nlms":
            return (self.mu / (self.delta + psi @ psi)) * psi
        if self.kind == "rls":
            Pp = self.P @ psi
            g = Pp / (self.lam + psi @ Pp)
            self.P = (self.P - np.outer(g, Pp)) / self.lam
            tr = np.trace(self.P)
            if tr > self.p_max:
                self.P *= self.p_max / tr
            return g
        Pm = self.P + self.q * np.eye(self.P.shape[0]) if self.q else self.P
        Pp = Pm @ psi
        g = Pp / (self.r + psi @ Pp)
        self.P = Pm - np.outer(g, Pp)
        return g
