"""Remark 3, eq. (19): the scheme (13), (15) with theta learned in the iteration domain only.

    tau_k = -gamma1 s + Phi theta_k + W eta_k                           (13)
    theta_k(t) = theta_{k-1}(t) - gamma2 Phi^T s,   theta_{-1} = 0      (19)
    eta_k = sat(eta_{k-1}) - gamma3 W^T s,          eta_{-1} = 0        (15)

(19) is the limit mu -> 1 of (14). Like (15) it acts within the sample: substituted in (13)
it adds the feedback `-gamma2 Phi Phi^T s`, so the sampled error `s_bar` is taken with
`K = gamma1 I + gamma2 Phi Phi^T + gamma3 W W^T`. The paper notes that (19) alone keeps
theta_k only L2-bounded (Remark 3 (ii)); there is no saturation on theta. The per-sample law
is `etilc_ros.laws.etilc.EtilcFamilyStep` (named `iteration_domain`).
"""

from __future__ import annotations

from etilc_ros.laws.etilc import EtilcLaw


class IterationDomainLaw(EtilcLaw):
    """Memory `theta` (n_theta) and `eta` (n_eta); mu is not used."""

    name = "iteration_domain"
