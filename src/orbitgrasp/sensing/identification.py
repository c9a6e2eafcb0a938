"""Client identification after the grasp: the client's ten inertial parameters from the wrist
F/T wrench and the end effector's motion (issue 16, part 3; extends eqs. (2) and (5)).

After the grasp the client is rigidly attached to the end effector, so in the wrist sensor's
frame ``s`` (the end-effector frame) the Newton-Euler equations of the client alone are linear
in its inertial parameters (no gravity in orbit)::

    -w_meas = Y(v, a) pi - b + n            Y = pin.bodyRegressor(v, a)                  (NE)

* ``v = [v_o; w]``: the sensor frame's twist in its own axes (``v_o`` of its origin);
* ``a = [dv_o/dt; dw/dt]``: Pinocchio's spatial acceleration in the same axes (the derivative of
  the body-axes twist; classical acceleration of the origin minus ``w x v_o``);
* ``pi = [m, m c, Ibar_xx, Ibar_xy, Ibar_yy, Ibar_xz, Ibar_yz, Ibar_zz]``
  (``pin.Inertia.toDynamicParameters``: mass, first moment, inertia about the sensor origin);
* ``w_meas``: the wrench the client exerts on the end effector (``Measurement.wrist_wrench``,
  sensor axes, about its origin), so the wrench *on* the client is ``-w_meas``;
* ``b``: the sensor's constant bias (6 extra parameters, :attr:`ClientIdentifier.estimate_bias`);
  ``n``: white noise of 1-sigma ``force_noise_N`` / ``torque_noise_Nm`` per channel.

Estimator (:class:`ClientIdentifier`):

1. **Recursive weighted least squares in information form.** Each sample adds
   ``Phi^T W Phi`` and ``Phi^T W y`` (``Phi = [-Y, I_6]``, ``y = w_meas``,
   ``W = diag(1/sigma^2)``) to the information matrix ``A`` and vector ``g``. This is RLS without
   forgetting (the client is rigid and does not change), exact, and keeps the covariance
   ``P = s^2 A^-1`` at no extra cost. The prior is Gaussian: the scenario's declared set
   (``[client.uncertainty]``: each bound read as a uniform distribution, :func:`set_prior`)
   around the nominal client as grasped, or without one a weak prior (100 % relative standard
   deviation); the bias's is the sensor's tare before the grasp. It makes ``A`` invertible from
   the first sample, so a direction the motion does not excite keeps the prior's variance (and
   mean) and reads as low confidence instead of a confident wrong number. ``s^2 = max(1, RSS / dof)`` inflates the
   covariance when the residuals are larger than the declared noise (model error, wrong sigma).
2. **Projection onto the physically consistent set.** The least-squares vector need not be a
   rigid body (early on, with little excitation, it often is not). The estimate is the
   consistent parameter vector closest to it in the metric of ``A`` (the maximum a posteriori
   estimate under the Gaussian posterior restricted to the consistent set), parametrized by the
   **log-Cholesky** factor of the pseudo-inertia::

       J(pi) = [[Sigma, m c], [m c^T, m]],  Sigma = tr(Ibar)/2 I - Ibar,   J = L L^T,
       L lower triangular with diagonal exp(theta_1..4) and free off-diagonals theta_5..10

   ``J > 0`` is exactly *full physical consistency* (Wensing, Kim and Slotine 2017: a mass
   density exists): it implies ``m > 0``, an inertia about the CoM that is positive definite and
   the strict triangle inequality of its principal moments. Every ``theta`` in R^10 gives such a
   body, so the projection is an unconstrained Gauss-Newton (Levenberg-Marquardt) problem in
   ``theta`` (and the free bias). Why projection after RLS rather than an EKF in ``theta``: the
   least-squares step stays linear and exact (no linearization error accumulates, no tuning of
   process noise), the covariance is the exact one of the linear problem, and the nonlinear step
   runs only when an estimate is asked for, not at every sample; when the LS vector is already
   consistent the projection returns it unchanged.
3. **Confidence.** The covariance of ``(m, c, I_c)`` (mass, CoM, inertia about the CoM) follows
   from ``P`` by first-order propagation through ``pi -> (m, c, I_c)``. :class:`ConfidenceRule`
   calls mass and CoM *confident* when ``std(m)/m`` and ``sqrt(tr cov c)`` are below thresholds
   (defaults 1 %, 5 mm: half the accuracy the issue asks, 2 %, 1 cm, so a confident estimate
   is within it at 2 sigma), and the inertia when ``sqrt(tr cov I_c) / |I_c|_F`` is (2.5 %
   against 5 %). The stated sigmas are honest on data the model holds for
   (``tests/test_identification.py``: normalized errors of mean square about 1).

:meth:`InertialEstimate.to_client_description` turns the estimate into a
:class:`~orbitgrasp.model.description.ClientDescription` (body frame at the estimated CoM, axes
parallel to the sensor's).

In the mission (``[client.identification]``): :class:`IdentificationFeed` hands the estimator
the mean of the F/T readings over every :attr:`IdentificationConfig.period` (100 Hz; the 1 kHz
readings with the F/T noise of ``[sensors]``), :class:`MeanRegressor` turns them into rows of
the period-mean Newton-Euler equations (no measured acceleration) after the grasp interface's
transient, and ``UnifiedController.identify`` switches the post-grasp model and the robust
force QP's set to the estimate by a blend once its mass and CoM are confident (docs/theory.md,
"In the mission"). Before the grasp the feed hands the controller the client's measured twists
every period, and :class:`FreeMotionCoM` bounds the client's CoM from its free motion: the robust
set the QP guards from the first post-grasp step, when the interaction force peaks, is cut to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from ..errors import ControllerInputError
from ..model.description import ClientDescription, RigidBody
from ..spatial import exp_so3, skew

NP = 10  # inertial parameters
MARGIN = 1e-6  # smallest eigenvalue of a projected pseudo-inertia, relative to its largest
MIN_SIGMA = 1e-3  # N or Nm: floor of the declared F/T noise (a noise-free scenario still weighs samples)
MIN_VELOCITY_SIGMA = 1e-4  # m/s: floor of the client velocity noise of FreeMotionCoM (a noise-free scenario)

# (row, col) of the strictly lower off-diagonal entries of the 4x4 log-Cholesky factor
_TRIL = [(1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (3, 2)]


# --------------------------------------------------------------------------------------------
# Parametrizations


_TRIU = np.triu_indices(3)  # (the upper triangle of a 3 x 3 inertia, row by row: xx xy xz yy yz zz)


def params_from_body(body: RigidBody, T: pin.SE3 | None = None) -> np.ndarray:
    """``pi`` (10) of a rigid body (frame at its CoM) placed at ``T`` in the sensor frame."""
    I = body.to_pinocchio()
    if T is not None:
        I = T.act(I)
    return np.array(I.toDynamicParameters())


def body_from_params(pi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(m, c, I_c)``: mass, CoM (sensor frame) and inertia about the CoM (sensor axes)."""
    m = float(pi[0])
    c = np.asarray(pi[1:4]) / m
    Ibar = inertia_matrix(pi[4:10])
    Sc = skew(c)
    return m, c, Ibar + m * Sc @ Sc  # parallel axis: Ibar = I_c - m [c]x^2


def inertia_matrix(p6) -> np.ndarray:
    """3x3 inertia from Pinocchio's order ``(xx, xy, yy, xz, yz, zz)``."""
    xx, xy, yy, xz, yz, zz = p6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """The 4x4 pseudo-inertia ``J = [[tr(Ibar)/2 I - Ibar, h], [h^T, m]]``; ``J > 0`` iff ``pi``
    is fully physically consistent."""
    Ibar = inertia_matrix(pi[4:10])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(Ibar) * np.eye(3) - Ibar
    J[:3, 3] = J[3, :3] = pi[1:4]
    J[3, 3] = pi[0]
    return J


def is_consistent(pi: np.ndarray, rtol: float = 1e-12) -> bool:
    """True if ``pi`` is a rigid body (pseudo-inertia positive definite)."""
    J = pseudo_inertia(pi)
    if not np.all(np.isfinite(J)):
        return False
    ev = np.linalg.eigvalsh(J)
    return bool(ev[0] > rtol * max(ev[-1], 1e-300))


def _with_margin(pi: np.ndarray, margin: float = MARGIN) -> np.ndarray:
    """``pi`` with the pseudo-inertia's eigenvalues floored at ``margin`` times the largest (the
    projection's minimizer can lie on the set's boundary, where ``J`` is singular)."""
    ev, U = np.linalg.eigh(pseudo_inertia(pi))
    if ev[0] >= margin * ev[-1]:
        return pi
    J = (U * np.maximum(ev, margin * ev[-1])) @ U.T
    Sigma = J[:3, :3]
    Ibar = np.trace(Sigma) * np.eye(3) - Sigma
    return np.array([J[3, 3], *J[:3, 3], Ibar[0, 0], Ibar[0, 1], Ibar[1, 1], Ibar[0, 2], Ibar[1, 2], Ibar[2, 2]])


def params_from_log_cholesky(theta: np.ndarray) -> np.ndarray:
    """``pi`` of ``J = L L^T`` (diagonal ``exp(theta[:4])``, off-diagonals ``theta[4:]``)."""
    L = np.diag(np.exp(theta[:4]))
    for k, (i, j) in enumerate(_TRIL):
        L[i, j] = theta[4 + k]
    J = L @ L.T
    Sigma = J[:3, :3]
    Ibar = np.trace(Sigma) * np.eye(3) - Sigma
    return np.array([J[3, 3], *J[:3, 3], Ibar[0, 0], Ibar[0, 1], Ibar[1, 1], Ibar[0, 2], Ibar[1, 2], Ibar[2, 2]])


def log_cholesky_from_params(pi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`params_from_log_cholesky` (``pi`` must be consistent)."""
    L = np.linalg.cholesky(pseudo_inertia(pi))
    return np.concatenate([np.log(np.diag(L)), [L[i, j] for i, j in _TRIL]])


def set_prior(nominal: RigidBody, T: pin.SE3 | None, uncertainty, samples: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (10, 10 x 10) of ``pi`` (sensor frame) over the declared uncertainty
    set (:class:`~orbitgrasp.model.uncertainty.ClientUncertainty` around ``nominal`` placed at
    ``T``): each bound ``w`` read as a uniform distribution on ``[-w, w]`` of the mass, the
    principal moments, the CoM (client axes) and the axes' angles, independently, plus the three
    products of inertia about the nominal principal axes, uniform with the spread the axes' angles
    give them (1 sigma at least 0.5 % of the mean moment). The moments are taken from ``samples``
    draws (a fixed stream) of the set: ``pi`` is not linear in the set's coordinates (the parallel
    axis term ``m c c^T`` of a CoM offset across the handle is of second order: a first-order map
    of the set would call it impossible). Floors (0.1 % of the mass and of each moment, 1 mm)
    keep the covariance invertible for zero bounds."""
    from ..model.uncertainty import principal_axes

    u = uncertainty
    ev, U = principal_axes(nominal.inertia)
    r3 = math.sqrt(3.0)
    w_m = max(u.mass, r3 * 1e-3 * nominal.mass)
    w_I = np.maximum(np.asarray(u.principal_moi, float), r3 * 1e-3 * ev)
    w_c = np.maximum(np.asarray(u.com, float), r3 * 1e-3)
    w_phi = np.asarray(u.axes, float)
    spread = (ev.max() + np.max(w_I)) - (ev.min() - np.max(w_I))
    w_p = np.maximum(w_phi / r3 * spread, 0.005 * ev.mean()) * r3
    rng = np.random.default_rng(16)
    P = np.empty((samples, NP))
    for k in range(samples):
        x = rng.uniform(-1.0, 1.0, 13)
        R = U @ exp_so3(x[7:10] * w_phi) if np.any(w_phi) else U
        D = np.diag(ev + x[1:4] * w_I)
        D[0, 1] = D[1, 0] = x[10] * w_p[0]
        D[0, 2] = D[2, 0] = x[11] * w_p[1]
        D[1, 2] = D[2, 1] = x[12] * w_p[2]
        body = RigidBody(nominal.mass + x[0] * w_m, np.asarray(nominal.com, float) + x[4:7] * w_c, R @ D @ R.T)
        P[k] = params_from_body(body, T)
    C = np.cov(P, rowvar=False)
    return P.mean(0), 0.5 * (C + C.T)


# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConfidenceRule:
    """When an estimate is good enough to be used (1-sigma bounds).

    Two groups: mass and CoM (``mass_rel_std``, ``com_std_m``), which decide the switch of the
    post-grasp model (they set the force map of eq. 19 and the stack's mass properties), and the
    inertia about the CoM (``inertia_rel_std``), which a motion about one axis cannot identify in
    full (:meth:`ClientIdentifier.estimate`; the model then takes the posterior's inertia, the
    prior's in the unexcited directions, and the set keeps the declared moment bounds where the
    estimate's are wider). ``__call__`` is the verdict of both groups together."""

    mass_rel_std: float = 0.01
    com_std_m: float = 0.005
    inertia_rel_std: float = 0.025

    def mass_com(self, mass_rel_std: float, com_std_m: float) -> bool:
        return bool(mass_rel_std < self.mass_rel_std and com_std_m < self.com_std_m)

    def inertia(self, inertia_rel_std: float) -> bool:
        return bool(inertia_rel_std < self.inertia_rel_std)

    def __call__(self, mass_rel_std: float, com_std_m: float, inertia_rel_std: float) -> bool:
        return self.mass_com(mass_rel_std, com_std_m) and self.inertia(inertia_rel_std)


@dataclass(frozen=True)
class InertialEstimate:
    """A physically consistent estimate of the grasped client, sensor frame.

    Attributes:
        params: ``pi`` (10), consistent; ``bias``: the F/T bias (6; zeros if not estimated).
        mass (kg), com (m, sensor frame), inertia (kg m^2, about the CoM, sensor axes).
        covariance: of ``[pi; bias]`` (16 x 16, or 10 x 10 without bias), the linear problem's.
        mass_rel_std, com_std_m, inertia_rel_std: the confidence figures (1 sigma).
        confident: the :class:`ConfidenceRule`'s verdict; samples: how many wrenches were used;
        projected: the least-squares vector was not consistent and was projected.
    """

    params: np.ndarray
    bias: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    covariance: np.ndarray
    mass_rel_std: float
    com_std_m: float
    inertia_rel_std: float
    confident: bool
    samples: int
    projected: bool
    mass_com_confident: bool | None = None
    cov_mci: np.ndarray | None = None

    @property
    def mass_com_ok(self) -> bool:
        """Mass and CoM confident (the switch; :class:`ConfidenceRule`)."""
        return self.confident if self.mass_com_confident is None else bool(self.mass_com_confident)

    def moment_std(self, R: np.ndarray) -> np.ndarray:
        """1-sigma of the moments of inertia about the axes ``R`` (columns, sensor axes): the
        diagonal of ``R^T I_c R`` (first order, from :attr:`cov_mci`)."""
        if self.cov_mci is None:
            return np.full(3, self.inertia_rel_std * np.linalg.norm(self.inertia))
        C = self.cov_mci[4:, 4:]
        out = np.empty(3)
        iu = _TRIU
        for k in range(3):
            u = np.asarray(R, float)[:, k]
            M = np.outer(u, u)
            g = np.where(iu[0] == iu[1], 1.0, 2.0) * M[iu]  # d(u^T I u) / d(triu entries)
            out[k] = math.sqrt(max(float(g @ C @ g), 0.0))
        return out

    def com_std(self, R: np.ndarray) -> np.ndarray:
        """1-sigma of the CoM along the axes ``R`` (columns, sensor axes)."""
        if self.cov_mci is None:
            return np.full(3, self.com_std_m)
        Rm = np.asarray(R, float)
        return np.sqrt(np.maximum(np.diag(Rm.T @ self.cov_mci[1:4, 1:4] @ Rm), 0.0))

    @property
    def body(self) -> RigidBody:
        """The client as a rigid body whose frame is at its CoM with the sensor's axes."""
        return RigidBody(self.mass, np.zeros(3), self.inertia)

    @property
    def sensor_T_client(self) -> pin.SE3:
        """Pose of that body frame in the sensor frame (``ee_T_client`` of the controller)."""
        return pin.SE3(np.eye(3), self.com.copy())

    def to_client_description(self, sensor_T_grasp: pin.SE3 | None = None, half_extents=None) -> ClientDescription:
        """The estimate as an orbitgrasp client: body frame at the estimated CoM, axes parallel
        to the sensor's; the grasp (handle) frame at ``sensor_T_grasp`` in the sensor frame
        (identity: the end effector holds the handle frame exactly). ``half_extents`` are for
        pictures only (the F/T data say nothing about the client's shape; default 0.5 m)."""
        T = sensor_T_grasp if sensor_T_grasp is not None else pin.SE3.Identity()
        client_T_grasp = self.sensor_T_client.inverse() * T
        desc = ClientDescription(
            body=self.body,
            grasp_rotation=np.array(client_T_grasp.rotation),
            grasp_translation=np.array(client_T_grasp.translation),
            half_extents=np.full(3, 0.5) if half_extents is None else np.asarray(half_extents, float),
        )
        desc.check()
        return desc


class ClientIdentifier:
    """Online estimate of the grasped client's inertial parameters (see the module docstring).

    Args:
        force_noise_N, torque_noise_Nm: the F/T sensor's white noise, 1 sigma per channel
            (the scenario's ``[sensors]``; floored at 1e-3).
        prior: the nominal client (a :class:`RigidBody` with its frame at its CoM) and its pose
            ``prior_T`` in the sensor frame, e.g. from the grasp; None: an uninformative prior.
        prior_rel_std: relative 1-sigma of the prior (mass; first moment on the scale
            ``m max(|c|, 0.1 m)``; inertia entries on the scale ``tr(Ibar)/3``).
        estimate_bias: estimate a constant F/T bias (6 more parameters); ``bias_std``: its prior
            1-sigma ``(force N, torque Nm)``.
        rule: the :class:`ConfidenceRule`.
    """

    def __init__(self, force_noise_N: float, torque_noise_Nm: float, prior: RigidBody | None = None,
                 prior_T: pin.SE3 | None = None, prior_rel_std: float = 1.0, estimate_bias: bool = True,
                 bias_std: tuple[float, float] = (5.0, 2.0), rule: ConfidenceRule = ConfidenceRule(),
                 prior_set=None, bias_mean: np.ndarray | None = None):
        sf, st = max(float(force_noise_N), MIN_SIGMA), max(float(torque_noise_Nm), MIN_SIGMA)
        self.W = np.array([sf, sf, sf, st, st, st]) ** -2
        self.estimate_bias = estimate_bias
        self.rule = rule
        self.n = NP + (6 if estimate_bias else 0)
        self.A = np.zeros((self.n, self.n))  # data information  sum Phi^T W Phi
        self.g = np.zeros(self.n)  # sum Phi^T W y
        self.yWy = 0.0
        self.samples = 0
        # prior (mean x0, information A0)
        if prior is not None and prior_set is not None:
            pi0, C0 = set_prior(prior, prior_T, prior_set)
            A0_pi = np.linalg.inv(C0)
        elif prior is not None:
            pi0 = params_from_body(prior, prior_T)
            m0, c0, _ = body_from_params(pi0)
            Ibar0 = inertia_matrix(pi0[4:10])
            s = prior_rel_std
            std = np.concatenate([[s * m0], np.full(3, s * m0 * max(np.linalg.norm(c0), 0.1)),
                                  np.full(6, s * np.trace(Ibar0) / 3.0)])
            A0_pi = np.diag(std**-2.0)
        else:  # uninformative: very wide around a unit body
            pi0 = params_from_body(RigidBody(1.0, np.zeros(3), np.eye(3) * 0.1))
            A0_pi = np.diag(np.full(NP, 1e-12))
        b0 = np.zeros(6) if bias_mean is None else np.asarray(bias_mean, float).reshape(6)
        self.x0 = np.concatenate([pi0, b0[: self.n - NP]])
        self.A0 = np.zeros((self.n, self.n))
        self.A0[:NP, :NP] = A0_pi
        if estimate_bias:
            self.A0[NP:, NP:] = np.diag(np.repeat(np.asarray(bias_std, float), 3) ** -2.0)
        self._theta = log_cholesky_from_params(pi0)  # warm start of the projection
        self._Y = np.zeros((6, NP))
        self._Phi = np.hstack([np.zeros((6, NP)), np.eye(6)]) if estimate_bias else None

    def regressor(self, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``Phi`` (6 x n) of one sample: ``w_meas = Phi [pi; b] + noise``."""
        Y = pin.bodyRegressor(pin.Motion(np.asarray(v, float)), pin.Motion(np.asarray(a, float)))
        if not self.estimate_bias:
            return -Y
        return np.hstack([-Y, np.eye(6)])

    def update(self, v: np.ndarray, a: np.ndarray, wrench: np.ndarray) -> None:
        """Add one sample: sensor twist ``v``, spatial acceleration ``a`` (sensor axes) and the
        measured wrench the client exerts on the sensor (force, torque; sensor axes)."""
        w = np.asarray(wrench, float)
        if w.shape != (6,) or not (np.all(np.isfinite(w)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
            raise ControllerInputError("identification sample: v, a and the wrench must be 6 finite numbers each")
        self.update_rows(pin.bodyRegressor(pin.Motion(np.asarray(v, float)), pin.Motion(np.asarray(a, float))), w)

    def update_rows(self, Y: np.ndarray, w: np.ndarray, weight: float = 1.0) -> None:
        """Add one sample given its Newton-Euler regressor ``Y`` (6 x 10; ``w = -Y pi + b``), e.g.
        the period-mean row of :class:`MeanRegressor`; ``weight``: the sample's information
        relative to one reading (the mean of ``weight`` readings)."""
        if self.estimate_bias:  # (Phi = [-Y, I], in a buffer that keeps the identity)
            Phi = self._Phi
            np.negative(Y, out=Phi[:, :NP])
        else:
            Phi = -Y
        PW = Phi.T * (self.W * float(weight))
        self.A += PW @ Phi
        self.g += PW @ w
        self.yWy += float(w @ (self.W * w)) * float(weight)
        self.samples += 1

    def update_batch(self, V: np.ndarray, Acc: np.ndarray, Wr: np.ndarray) -> None:
        """:meth:`update` for each row of ``V, Acc, Wr`` (N x 6 each)."""
        for v, a, w in zip(V, Acc, Wr):
            self.update(v, a, w)

    # ----------------------------------------------------------------------------------------
    def least_squares(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The unconstrained posterior mean ``x``, its information matrix and the residual
        variance factor ``s^2``."""
        H = self.A + self.A0
        x = np.linalg.solve(H, self.g + self.A0 @ self.x0)
        dof = 6 * self.samples - self.n
        s2 = 1.0
        if dof > 0:
            rss = self.yWy - 2.0 * self.g @ x + x @ self.A @ x
            s2 = max(1.0, rss / dof)
        return x, H, s2

    def _project(self, x: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, bool]:
        """The consistent ``[pi; b]`` nearest to ``x`` in the metric ``H`` (log-Cholesky, LM)."""
        if is_consistent(x[:NP], 1e-9):
            self._theta = log_cholesky_from_params(x[:NP])
            return x, False
        nb = self.n - NP
        # H = R^T R: residual r(z) = R (f(z) - x), z = [theta; b]
        R = np.linalg.cholesky(H).T
        z = np.concatenate([self._theta, x[NP:]])

        def f(z):
            return np.concatenate([params_from_log_cholesky(z[:NP]), z[NP:]])

        r = R @ (f(z) - x)
        cost = r @ r
        lam = 1e-3
        with np.errstate(all="ignore"):  # a rejected trial step may overflow exp(); it is discarded
            z = self._levenberg_marquardt(f, R, x, z, r, cost, lam, nb)
        pi = _with_margin(params_from_log_cholesky(z[:NP]))
        self._theta = log_cholesky_from_params(pi)
        return np.concatenate([pi, z[NP:]]), True

    def _levenberg_marquardt(self, f, R, x, z, r, cost, lam, nb):
        for _ in range(100):
            Jf = np.zeros((self.n, self.n))
            for k in range(NP):
                h = 1e-6 * max(1.0, abs(z[k]))
                dz = np.zeros(self.n)
                dz[k] = h
                Jf[:, k] = (f(z + dz) - f(z - dz)) / (2 * h)
            Jf[NP:, NP:] = np.eye(nb)
            Jr = R @ Jf
            JtJ = Jr.T @ Jr
            step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), -Jr.T @ r)
            z_new = z + step
            r_new = R @ (f(z_new) - x)
            c_new = r_new @ r_new
            if np.isfinite(c_new) and c_new < cost:
                z, r, lam = z_new, r_new, max(lam / 3, 1e-9)
                converged = cost - c_new <= 1e-12 * (1 + cost)
                cost = c_new
                if converged:
                    break
            else:
                lam *= 10
                if lam > 1e10:
                    break
        return z

    def estimate(self) -> InertialEstimate:
        """The current physically consistent estimate with its confidence."""
        x, H, s2 = self.least_squares()
        xc, projected = self._project(x, H)
        P = s2 * np.linalg.inv(H)
        pi = xc[:NP]
        m, c, Ic = body_from_params(pi)
        # first-order propagation of P through pi -> (m, c, I_c)
        def out(p):
            mm, cc, II = body_from_params(p)
            return np.concatenate([[mm], cc, II[_TRIU]])

        G = np.zeros((10, NP))
        for k in range(NP):
            h = 1e-7 * max(1.0, abs(pi[k]))
            d = np.zeros(NP)
            d[k] = h
            G[:, k] = (out(pi + d) - out(pi - d)) / (2 * h)
        C = G @ P[:NP, :NP] @ G.T
        mass_rel = float(np.sqrt(C[0, 0]) / m)
        com_std = float(np.sqrt(np.trace(C[1:4, 1:4])))
        # Frobenius: off-diagonal entries count twice
        wts = np.array([1, 2, 2, 1, 2, 1], float)
        inertia_rel = float(np.sqrt(np.sum(wts * np.diag(C)[4:])) / np.linalg.norm(Ic))
        return InertialEstimate(
            params=pi.copy(), bias=xc[NP:].copy() if self.estimate_bias else np.zeros(6), mass=m, com=c, inertia=Ic,
            covariance=P, mass_rel_std=mass_rel, com_std_m=com_std, inertia_rel_std=inertia_rel,
            confident=self.rule(mass_rel, com_std, inertia_rel), samples=self.samples, projected=projected,
            mass_com_confident=self.rule.mass_com(mass_rel, com_std), cov_mci=C,
        )


# --------------------------------------------------------------------------------------------
# Hand-off from the mission loop (issue 16: identification in the mission)


@dataclass(frozen=True)
class IdentificationConfig:
    """``[client.identification]`` in SI units: the estimator's rate and the model switch.

    Attributes:
        period: s between two samples handed to the estimator (the mission hands over the mean
            of the wrist wrench over the period and the servicer state at its end at this rate;
            0.01 s = 100 Hz).
        settle_time: s after the grasp whose samples are not used (the grasp interface's own
            transient: the client still moves relative to the wrist, :class:`MeanRegressor`).
        excitation: rad, the amplitude of :class:`Excitation` (0: none); ``excitation_time``: s,
            its length, from ``settle_time`` after the grasp on.
        tare_time: s of unloaded F/T readings before the grasp that measure the sensor's bias
            (the bias's prior: their mean, 1-sigma ``noise / sqrt(readings)``); 0: no tare
            (the bias's prior is zero with 5 N, 2 Nm).
        estimate_period: s between two (projected) estimates, i.e. two confidence checks.
        blend_time: s over which the post-grasp model and the force QP's set move from the
            nominal client to the estimate (quintic, updated every ``period``).
        set_sigma: the shrunk set is the estimate +- ``set_sigma`` standard deviations (never
            wider than the declared set).
        rule: the :class:`ConfidenceRule` that decides the switch.
        force_noise_N, torque_noise_Nm: the F/T sensor's noise per reading (the scenario's
            ``[sensors]``, one reading per control step).
        pre_grasp_com: before the grasp, estimate the client's CoM from its measured free
            motion (:class:`FreeMotionCoM`, one twist per ``period``) and, at the grasp, start the
            post-grasp model and the robust set from it (the set's CoM bounds: the declared ones
            intersected with the estimate +- ``set_sigma`` standard deviations).
        client_velocity_noise, client_rate_noise, client_attitude_noise, client_rate_scale: the
            client sensors' white noise per reading (m/s, rad/s, rad) and rate scale of
            ``[sensors]`` (the twists handed to :class:`FreeMotionCoM` are the plant's with them).
    """

    period: float = 0.01
    settle_time: float = 0.3
    tare_time: float = 1.0
    excitation: float = 0.0
    excitation_time: float = 4.0
    estimate_period: float = 0.1
    blend_time: float = 1.0
    set_sigma: float = 4.0
    rule: ConfidenceRule = ConfidenceRule()
    force_noise_N: float = 0.0
    torque_noise_Nm: float = 0.0
    pre_grasp_com: bool = True
    client_velocity_noise: float = 0.0
    client_rate_noise: float = 0.0
    client_attitude_noise: float = 0.0
    client_rate_scale: float = 1.0


class Excitation:
    """A small rotation of the held client about its (nominal) CoM after the grasp, for the
    inertia about the CoM: the post-grasp end-effector reference (eq. 15's ``R_e, p_e, v_e,
    a_e``, world axes) turned by ``theta(t)`` (end-effector axes, rad),

        theta_i(t) = A sin^2(pi tau / T) sin(2 pi f_i tau + phi_i),   tau = t - t_0 in [0, T],

    ``f = (0.35, 0.5, 0.65) Hz``, ``phi = (0, 2, 4) rad``, about the world point ``center``. The
    controller puts it :attr:`CENTER` = 60 % of the way from the wrist to the nominal CoM: near
    the CoM, the wrist torque is mostly ``I_c dw/dt`` about it, the direct measurement of the
    inertia that a de-tumbling about one axis does not give (docs/theory.md), and the CoM still
    moves (``0.4 x`` the lever), which the mass needs: turning about the CoM itself leaves mass
    and first moment nearly collinear in the data. ``A = 1 mrad`` turns a 70 kg m^2 client with up
    to 0.013 rad/s^2 (about 1 N m) and pushes a 350 kg client 1 m from the wrist with about 2 N:
    well inside the interaction limits. Outside ``[t_0, t_0 + T]`` the reference is ``base``."""

    FREQ = np.array([0.35, 0.5, 0.65])
    PHASE = np.array([0.0, 2.0, 4.0])
    CENTER = 0.6

    def __init__(self, base, center: np.ndarray, t0: float, duration: float, amplitude: float):
        self.base, self.c, self.t0, self.T, self.A = base, np.asarray(center, float), float(t0), float(duration), float(amplitude)
        self.t_end = self.t0 + self.T
        self._r0 = np.asarray(base.p_e, float) - self.c
        self._R0 = np.asarray(base.R_e, float)
        self._R0T = self._R0.T
        self._w = 2 * np.pi * self.FREQ

    def theta(self, t: float) -> np.ndarray:
        tau = min(max(t - self.t0, 0.0), self.T)
        return self.A * math.sin(math.pi * tau / self.T) ** 2 * np.sin(self._w * tau + self.PHASE)

    def _rotation(self, t: float) -> np.ndarray:
        return self._R0 @ pin.exp3(self.theta(t))

    def _pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        R = self._rotation(t)
        return R, self.c + R @ self._R0T @ self._r0

    def __call__(self, t: float):
        """The reference at ``t`` (the base one outside the excitation)."""
        if not (self.t0 < t < self.t_end):
            return self.base
        h = 1e-3  # central differences of the smooth pose: O(h^2) ~ 1e-8 relative
        (Rm, pm), (R, p), (Rp, pp) = self._pose(t - h), self._pose(t), self._pose(t + h)
        Rmm, Rpp = self._rotation(t - 2 * h), self._rotation(t + 2 * h)
        w = pin.log3(Rp @ Rm.T) / (2 * h)  # world axes
        dw = (pin.log3(Rpp @ R.T) - pin.log3(R @ Rmm.T)) / (4 * h * h)
        v = (pp - pm) / (2 * h)
        a = (pp - 2 * p + pm) / (h * h)
        return replace(self.base, R_e=R, p_e=p, v_e=np.concatenate([v, w]), a_e=np.concatenate([a, dw]))


class MeanRegressor:
    """Rows of (NE) averaged over each sample period: no acceleration is measured or differentiated.

    Over a period ``[t_0, t_1]`` (length ``H``) the mean of (NE) is exactly
    ``mean(w) = -(mean Y_v(v) + Y_a((v(t_1) - v(t_0)) / H)) pi + b``, with ``Y_v(v) = Y(v, 0)``
    (the velocity products) and ``Y_a(a) = Y(0, a)`` linear in ``a``: the mean acceleration is the
    twist's change over the period divided by its length. ``mean Y_v`` is the trapezoid of the two
    end twists (the velocity products vary slowly: second order in ``H``). ``mean(w)`` is the
    mean of the F/T sensor's readings over the period (one per control step); its noise is the
    readings' divided by the square root of their number, so a row weighs as many readings
    (:meth:`ClientIdentifier.update_rows`) and the rows are independent. The rows of the first
    ``settle`` seconds after ``t_grasp`` are dropped: the grasp interface's transient, in which the
    client still moves relative to the wrist and (NE) with the wrist's motion does not hold
    (docs/theory.md).
    """

    def __init__(self, identifier: ClientIdentifier, t_grasp: float, settle: float = 0.0):
        if not (settle >= 0 and math.isfinite(settle)):
            raise ValueError("identification: settle_time must be >= 0")
        self.identifier = identifier
        self.t_use = float(t_grasp) + float(settle) - 1e-9
        self._prev: tuple[float, np.ndarray] | None = None
        self._zero = pin.Motion.Zero()

    def add(self, t: float, v: np.ndarray, w_mean: np.ndarray, readings: int) -> None:
        """The period ending at ``t``: the sensor frame's body twist ``v`` at ``t`` and the mean
        ``w_mean`` of the ``readings`` wrench readings since the last call."""
        v, w = np.asarray(v, float), np.asarray(w_mean, float)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w)) and math.isfinite(t)):
            self._prev = None  # (a rejected measurement: the controller's own guard reports it)
            return
        prev, self._prev = self._prev, (float(t), v.copy())
        if prev is None or readings < 1:
            return
        t0, v0 = prev
        H = float(t) - t0
        if H <= 0 or t0 < self.t_use:
            return
        Y = 0.5 * (pin.bodyRegressor(pin.Motion(v0), self._zero) + pin.bodyRegressor(pin.Motion(v), self._zero))
        Y += pin.bodyRegressor(self._zero, pin.Motion((v - v0) / H))
        self.identifier.update_rows(Y, w, weight=readings)


class FreeMotionCoM:
    """The client's CoM in its body frame from its measured free motion *before* the grasp.

    A camera (or the scenario's client sensors) measures the client's body frame: the pose of
    its geometry, where the handle is, not of its CoM. Before the grasp the client is a free
    rigid body, so its CoM moves with a constant velocity (in orbit, relative motion adds a
    nearly constant acceleration over the approach), while the body frame's origin ``o``,
    ``d`` from the CoM in body axes (``c = o + R d``), circles around it:

        v_o(t) = v_c + a_c (t - t_0) - R(t) [w(t)]x d                                   (FM)

    (``v_o``: the origin's velocity, world axes; ``R``: the client's attitude; ``w``: its body
    rates), linear in ``z = [d; v_c; a_c]``. Each measured twist adds three rows to weighted
    least squares in information form, without a prior: the estimate is the data's alone, so it
    is independent of the declared set it is intersected with (:meth:`interval`) and of the
    post-grasp F/T estimate.

    * **Noise in the regressor.** The rates in ``[w]x`` are measured too (errors in variables):
      their noise ``n`` adds ``E[[n]x^T [n]x] = 2 sigma_w^2 I`` per row to the information about
      ``d``, information that is not in the data, and would make a direction the motion does
      not excite (along a steady spin axis) look identified with a small, false sigma, and pull
      its estimate to zero. :meth:`estimate` subtracts that expectation (corrected least squares,
      consistent) from the information about ``d`` with the nuisance ``v_c, a_c`` eliminated, and
      calls a direction observed only if what is left exceeds 6 times the subtraction's own
      spread (``sqrt(N) 2 sigma_w^2``). Along an unobserved direction ``u`` the estimate is 0
      and the truth within ``+-d_max`` (the largest offset of the declared set), so ``P`` gets
      ``d_max^2 u u^T``: an axis along it keeps the declared bound (:meth:`interval`), an axis
      with a small part ``u_j`` of it a ``|u_j| d_max`` more.
    * **Noise of a row**: the twist's declared white noise (floored at
      :data:`MIN_VELOCITY_SIGMA`, so a noise-free scenario still states a finite precision) plus
      what the rate and attitude noise make of the largest ``|d|`` of the set;
      ``s^2 = max(1, RSS/dof)`` inflates the covariance when the residuals are larger (model
      error, an unplanned contact).
    * Not handled: a scale error of the rates (``[sensors] client_rate_scale``) is the same data as
      a scaled ``d`` (no residual shows it), so the controller does not use the estimate then.
    """

    UNOBSERVED = 1e12  # m^2: the variance of a direction the motion does not excite (no d_max given)

    def __init__(self, velocity_noise: float = 0.0, rate_noise: float = 0.0, attitude_noise: float = 0.0,
                 d_max: float = 0.0):
        sv = max(float(velocity_noise), MIN_VELOCITY_SIGMA)
        self.sigma2 = sv * sv + (float(d_max) * float(rate_noise)) ** 2  # attitude: see add()
        self.rate2 = float(rate_noise) ** 2
        self.attitude_noise = float(attitude_noise)
        self.d_max = float(d_max)
        self.A = np.zeros((9, 9))
        self.g = np.zeros(9)
        self.yWy = 0.0
        self.noise_info = 0.0  # sum over rows of 2 sigma_r^2 / s_row^2: the regressor noise's share of A_dd
        self.noise_info2 = 0.0  # (its squares: the share's spread)
        self.samples = 0
        self.t0: float | None = None
        self._Phi = np.hstack([np.zeros((3, 3)), np.eye(3), np.zeros((3, 3))])

    def add(self, t: float, R: np.ndarray, v_body: np.ndarray, w_body: np.ndarray) -> None:
        """One measured twist: attitude ``R`` (body to world), the origin's velocity ``v_body``
        and the rates ``w_body``, both in body axes (``Measurement.client_twist``)."""
        R = np.asarray(R, float)
        w = np.asarray(w_body, float)
        y = R @ np.asarray(v_body, float)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(w)) and math.isfinite(t)):
            return
        if self.t0 is None:
            self.t0 = float(t)
        Phi = self._Phi  # [-R [w]x, I, (t - t_0) I] (the identity block stays)
        Phi[:, :3] = -R @ skew(w)
        Phi[[0, 1, 2], [6, 7, 8]] = float(t) - self.t0
        # the attitude noise turns R [w]x d by about |w| |d| sigma_theta, and [w]x by |w| sigma_theta
        wa2 = (math.sqrt(float(w.dot(w))) * self.attitude_noise) ** 2
        s2 = self.sigma2 + wa2 * self.d_max**2
        self.A += Phi.T @ Phi / s2
        self.g += Phi.T @ y / s2
        self.yWy += float(y @ y) / s2
        ni = 2.0 * (self.rate2 + wa2) / s2
        self.noise_info += ni
        self.noise_info2 += ni * ni
        self.samples += 1

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """``(d, cov_d)``: the CoM offset from the body origin (body axes, m) and its covariance
        (3 x 3; ``d_max^2`` along a direction the motion does not excite, :attr:`UNOBSERVED`
        without a ``d_max``)."""
        unobserved = np.eye(3) * self.UNOBSERVED
        if self.samples < 4:
            return np.zeros(3), unobserved
        A, g = self.A, self.g
        Axx = A[3:, 3:] + 1e-12 * np.trace(A[3:, 3:]) / 6 * np.eye(6)
        K = np.linalg.solve(Axx, A[3:, :3])
        Ad = A[:3, :3] - A[:3, 3:] @ K  # the information about d, v_c and a_c eliminated
        gd = g[:3] - K.T @ g[3:]
        Ad = 0.5 * (Ad + Ad.T) - self.noise_info * np.eye(3)  # corrected for the rates' noise
        lam, V = np.linalg.eigh(Ad)
        floor = 6.0 * math.sqrt(self.noise_info2) + 1e-9 * max(float(lam[-1]), 0.0)
        obs = lam > floor
        if not np.any(obs):
            return np.zeros(3), unobserved
        Vo, lo = V[:, obs], lam[obs]
        d = Vo @ ((Vo.T @ gd) / lo)
        # residuals with the nuisance fitted at this d
        x = np.linalg.solve(Axx, g[3:] - A[3:, :3] @ d)
        z = np.concatenate([d, x])
        dof = 3 * self.samples - 3 - 6
        rss = self.yWy - 2.0 * g @ z + z @ A @ z
        s2 = max(1.0, rss / dof) if dof > 0 else 1.0
        P = s2 * (Vo / lo) @ Vo.T
        if not np.all(obs):  # d's part along an unobserved direction u is 0 here, in truth within +-d_max
            Vu = V[:, ~obs]
            P += (self.d_max**2 if self.d_max > 0 else self.UNOBSERVED) * (Vu @ Vu.T)
        return d, 0.5 * (P + P.T)

    def interval(self, k: float, center: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Per body axis, the declared bound ``center +- half`` intersected with the estimate
        ``+- k`` standard deviations: ``(new center, new half-width, ok)``; ``ok`` False (and the
        declared bound returned) if the two do not overlap on some axis: the data contradict the
        declaration (not used)."""
        d, P = self.estimate()
        c0, h0 = np.asarray(center, float), np.asarray(half, float)
        sd = np.sqrt(np.maximum(np.diag(P), 0.0))
        lo, hi = np.maximum(c0 - h0, d - k * sd), np.minimum(c0 + h0, d + k * sd)
        if np.any(lo > hi):
            return c0.copy(), h0.copy(), False
        return 0.5 * (lo + hi), 0.5 * (hi - lo), True


IDENTIFICATION_METRICS = ("client_id_mass_error_rel", "client_id_com_error_m", "client_id_inertia_error_rel", "client_id_time_s")


def estimate_errors(est: InertialEstimate, true_params: np.ndarray) -> dict:
    """The estimate's errors against the true client ``pi`` (sensor frame): mass (relative), CoM
    (m), inertia about the CoM (Frobenius norm, relative)."""
    m, c, Ic = body_from_params(true_params)
    return {
        "client_id_mass_error_rel": float(abs(est.mass - m) / m),
        "client_id_com_error_m": float(np.linalg.norm(est.com - c)),
        "client_id_inertia_error_rel": float(np.linalg.norm(est.inertia - Ic) / np.linalg.norm(Ic)),
    }


class IdentificationFeed:
    """The mission's hand-off to the controller's estimator (``UnifiedController.identify``).

    After the grasp the F/T sensor gives one reading per control step, the true wrench plus the
    white noise of ``[sensors]``. Every ``period`` (a whole number of control steps; the compiled
    mission loop ends its blocks there) the mission hands over the mean of the readings since
    the last hand-off (the true wrenches' mean, summed by the compiled loop for its steps, plus
    the mean noise drawn at once: 1-sigma ``noise / sqrt(readings)``, an own random stream, seed
    ``[sensors] seed + 16``) with the plant's measurement of that step (the wrist twist comes from
    the measured joint and base velocities). At the grasp the sensor's tare (the mean of
    ``tare_time`` of unloaded readings: the white-noise sensor has no bias, so noise only) goes to
    the controller as the bias's prior. It also keeps the true client as grasped (the plant's
    client at the measured grasp pose) for the ``client_id_*`` metrics.
    """

    def __init__(self, ctrl, plant, control_period: float, seed: int = 0):
        idc = ctrl.config.identification
        self.ctrl, self.plant = ctrl, plant
        self.dt = float(control_period)
        self.every = max(1, int(round(idc.period / control_period)))
        self.sigma = np.array([idc.force_noise_N] * 3 + [idc.torque_noise_Nm] * 3, float)
        self.rng = np.random.default_rng(seed + 16)
        self.true_params: np.ndarray | None = None
        self._last = self._added = self._last_pre = -1
        self.rng_pre = np.random.default_rng(seed + 17)  # (the client twists' noise before the grasp)
        self._sum = np.zeros(6)
        self._count = 0

    @classmethod
    def for_mission(cls, ctrl, plant, control_period: float, seed: int = 0):
        """A feed if the controller identifies the client (``[client.identification]``), else None."""
        if getattr(ctrl, "config", None) is None or getattr(ctrl.config, "identification", None) is None:
            return None
        return cls(ctrl, plant, control_period, seed)

    def grasped(self, meas) -> None:
        """At the grasp (the plant's true measurement): the true client in the sensor frame, and
        the sensor's tare for the controller."""
        from ..spatial import rotation_from_quat_xyzw

        q, _ = self.ctrl.state(meas)
        world_T_ee = self.ctrl._dyn_s.ee_placement(q)
        world_T_client = pin.SE3(rotation_from_quat_xyzw(meas.client_quaternion), np.asarray(meas.client_position, float))
        self.true_params = params_from_body(self.plant.client_desc.body, world_T_ee.inverse() * world_T_client)
        readings = int(round(self.ctrl.config.identification.tare_time / self.dt))
        if readings > 0:
            self.ctrl.ft_tare = self.rng.normal(0.0, 1.0, 6) * self.sigma / math.sqrt(readings)
        self._sum[:] = 0.0
        self._count = 0

    def next_stop(self, k: int) -> int:
        """The next step after ``k`` at which a sample is due (the compiled loop stops there)."""
        return (k // self.every + 1) * self.every

    def at_step(self, k: int, meas, compiled=None, measured: bool = True) -> None:
        """Step ``k``'s plant measurement after the grasp. ``compiled``: ``(sum, count)`` of the
        true wrenches of the compiled loop's steps since its last call
        (``CompiledLoop.wrench_sum``); ``measured``: step ``k`` ran in Python, so its wrench is
        ``meas``'s (False: the compiled loop ran it, it is in ``compiled``). The mean (noisy) is
        handed over when a sample is due."""
        if not meas.grasped:
            self._before_grasp(k, meas)
            return
        if compiled is not None:
            self._sum += np.asarray(compiled[0], float)
            self._count += int(compiled[1])
        if measured and k != self._added:
            self._added = k
            self._sum += np.asarray(meas.wrist_wrench, float)
            self._count += 1
        if k % self.every or self._count == 0 or k == self._last:
            return
        self._last = k
        n = self._count
        w = self._sum / n + self.rng.normal(0.0, 1.0, 6) * self.sigma / math.sqrt(n)
        self._sum[:] = 0.0
        self._count = 0
        self.ctrl.identify(replace(meas, wrist_wrench=w), readings=n)

    @property
    def pre_grasp(self) -> bool:
        """The controller takes the client's twists before the grasp (:class:`FreeMotionCoM`)."""
        return getattr(self.ctrl, "_com_pre", None) is not None

    def _before_grasp(self, k: int, meas) -> None:
        """Every ``period`` before the grasp: the client's measured twist and attitude (the
        plant's, with the client sensors' declared noise, an own random stream) for the
        controller's :class:`FreeMotionCoM`."""
        if not self.pre_grasp or k % self.every or k == self._last_pre:
            return
        from ..spatial import rotation_from_quat_xyzw

        self._last_pre = k
        idc = self.ctrl.config.identification
        R = rotation_from_quat_xyzw(meas.client_quaternion)
        if idc.client_attitude_noise > 0:
            R = R @ exp_so3(self.rng_pre.normal(0.0, idc.client_attitude_noise, 3))
        tw = np.asarray(meas.client_twist, float)
        v = tw[:3] + self.rng_pre.normal(0.0, 1.0, 3) * idc.client_velocity_noise
        w = idc.client_rate_scale * tw[3:] + self.rng_pre.normal(0.0, 1.0, 3) * idc.client_rate_noise
        self.ctrl.observe_client(meas.t, R, v, w)

    def metrics(self) -> dict:
        """``client_id_*``: errors of the estimator's last estimate (the model uses it, or one
        within a standard deviation of it in mass and CoM, once it switched), and the time after
        the grasp of the switch (None: never switched)."""
        out = dict.fromkeys(IDENTIFICATION_METRICS)
        ctrl = self.ctrl
        est = ctrl.last_client_estimate or ctrl.client_estimate
        if est is not None and self.true_params is not None:
            out.update(estimate_errors(est, self.true_params))
        out["client_id_time_s"] = ctrl.client_id_time
        ident = getattr(ctrl, "_ident", None)  # the rows the estimator took by the end (the last estimate may be older)
        out["client_id_samples"] = (int(ident.identifier.samples) if ident is not None
                                    else None if est is None else int(est.samples))
        return out
