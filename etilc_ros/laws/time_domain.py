"""Remark 3, eq. (20): the scheme (13), (15) with theta learned in the time domain only.

    tau_k = -gamma1 s + Phi theta_k + W eta_k                                   (13)
    dtheta_k = -gamma2 Phi^T s,   theta_k(0) = theta_{k-1}(T),  theta_{-1}(T) = 0   (20)
    eta_k = sat(eta_{k-1}) - gamma3 W^T s                                       (15)

(20) is the limit mu -> 0 of (14): a classical adaptive law whose estimate carries over from
the end of one trial to the start of the next. Over a held sample the forcing is constant,
so `theta+ = theta - dt gamma2 Phi^T s_bar` is its exact solution. The per-sample law is
`etilc_ros.laws.etilc.EtilcFamilyStep` (named `time_domain`).
"""

from __future__ import annotations

from etilc_ros.laws.etilc import EtilcLaw


class TimeDomainLaw(EtilcLaw):
    """Memory `theta` (n_theta, only theta_{k-1}(T) is used) and `eta` (n_eta); mu is not used."""

    name = "time_domain"
