"""What a per-frame solver returns: :class:`FrameSolution`, in full, camera and body axes."""
from dataclasses import dataclass, field

import numpy as np

from vgraph.results import FrameEstimate


@dataclass
class FrameSolution:
    """A per-frame solution in full, camera and body axes.

    Attributes
    ----------
    method : str
    status : str
        As :class:`vgraph.results.FrameEstimate.status`.
    n_features : int
        Features used.
    omega_cam : array, shape (3,)
        Rates, paper camera axes, rad/s.
    t_solver : array, shape (3,)
        The solver's own translation direction, unit, paper camera axes (J1, J2: ``V``; J3: the
        step-one FOE ``(mu_F, nu_F, 1)`` normalised), signed along the motion.
    t_cam : array, shape (3,)
        The direction alpha and beta come from (J1, J3: the parallax step; J2: ``t_solver``).
    cost : float
        The method's cost at the solution: J1 Eq. 26 (with the eliminated depths), J2 Eq. 33
        (``sum e2^2`` with ``|V| = V_trim``), J3 Eq. 41 (``sum e3^2``); sums of squares, no 1/2.
    converged : bool
    n_iter : int
    omega_body : array, shape (3,)
        Body rates (p, q, r), rad/s.
    alpha, beta : float
        Body wind-axis angles, rad.
    sigma_omega : array, shape (3,)
        Standard deviations of the body rates, rad/s (see :mod:`vgraph.frame.uncertainty`).
    sigma_alpha, sigma_beta : float
        Predicted standard deviations of alpha, beta, rad; inf where the frame holds no
        direction information, NaN where no direction was fitted.
    sigma_flow : float
        Flow noise estimated from the frame's residuals, 1/s.
    cov_omega_cam : array, shape (3, 3) or None
        Covariance of ``omega_cam``, (rad/s)^2.
    cov_wind : array, shape (2, 2) or None
        Linearised covariance of (alpha, beta), rad^2 (before the information bound).
    bias_wind : array, shape (2,)
        First-order noise bias of (alpha, beta), rad (diagnostic; NaN where not computed).
    inv_depth : array, shape (N,) or None
        J1 only: each feature's inverse depth ``1/d`` at ``|V| = V_trim``, 1/m.
    foe_info : dict or None
        The parallax step's ``info`` (J1, J3).
    response : dict or None
        How the solution moves with the measured flow, to first order, and the flow noise
        estimated from the residuals (:func:`vgraph.frame.uncertainty.linear_response`): what
        every sigma is built from.
    """

    method: str
    status: str
    n_features: int
    omega_cam: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    t_solver: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    t_cam: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cost: float = np.nan
    converged: bool = False
    n_iter: int = 0
    omega_body: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alpha: float = np.nan
    beta: float = np.nan
    sigma_omega: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    inv_depth: np.ndarray | None = None
    foe_info: dict | None = None
    sigma_alpha: float = np.nan
    sigma_beta: float = np.nan
    sigma_flow: float = np.nan
    cov_omega_cam: np.ndarray | None = None
    cov_wind: np.ndarray | None = None
    bias_wind: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    response: dict | None = field(default=None, repr=False)

    def to_estimate(self, t_s):
        """The :class:`FrameEstimate` of this solution at time ``t_s``."""
        return FrameEstimate(t_s=float(t_s), omega=np.array(self.omega_body, dtype=float),
                             alpha=float(self.alpha), beta=float(self.beta),
                             sigma_omega=np.array(self.sigma_omega, dtype=float),
                             sigma_alpha=float(self.sigma_alpha),
                             sigma_beta=float(self.sigma_beta),
                             n_features=int(self.n_features), status=self.status)
