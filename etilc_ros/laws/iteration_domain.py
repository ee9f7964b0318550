"""Remark 3, eq. (19): the scheme (13), (15) with theta learned in the iteration domain only.

    tau_k = -gamma1 s + Phi theta_k + W eta_k                           (13)
    theta_k(t) = theta_{k-1}(t) - gamma2 Phi^T s,   theta_{-1} = 0      (19)
    eta_k = sat(eta_{k-1}) - gamma3 W^T s,          eta_{-1} = 0        (15)

(19) is the limit mu -> 1 of (14). Like (15) it acts within the sample: substituted in (13)
it adds the feedback `-gamma2 Phi Phi^T s`, so the sampled error `s_bar` is taken with
`K = gamma1 I + gamma2 Phi Phi^T + gamma3 W W^T`. The paper notes that (19) alone keeps
theta_k only L2-bounded (Remark 3 (ii)); there is no saturation on theta.
"""

from __future__ import annotations

from etilc_ros.laws.etilc import EtilcLaw
from etilc_sim.model import Vector


class IterationDomainLaw(EtilcLaw):
    """Memory `theta` (n_theta) and `eta` (n_eta); mu is not used."""

    name = "iteration_domain"

    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        g = self.gains
        terms = self._tracking_terms_at(j, q, dq)
        phi, w = terms.phi, terms.w
        gain = self._gamma1_identity + g.gamma2 * (phi @ phi.T) + g.gamma3 * (w @ w.T)
        s_bar = g.sampling.sampled_error(terms.s, gain, dt)
        self._accumulate_s(j, terms.s, dt)
        theta = self._theta_previous[j] - g.gamma2 * (phi.T @ s_bar)
        eta = self._eta_previous[j] - g.gamma3 * (w.T @ s_bar)
        self._current["theta"][j] = theta
        self._current["eta"][j] = eta
        return -g.gamma1 * s_bar + phi @ theta + w @ eta
