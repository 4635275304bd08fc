"""The maximum-likelihood refinement of a hand-eye calibration from absolute poses: X and the
calibration target's pose fitted jointly to every station's observed target pose, each
station's residual weighted by the covariance of the noise of the poses it came from (the
camera's estimate of the target and the tracker's or robot's pose of the marker, propagated).

Station i predicts the target in the camera as ``C_i = X^-1 H_i Y``: eye in hand ``H_i =
G_i^-1`` and ``Y`` the target in the tracker's world (target2base); eye to hand ``H_i = G_i``
and ``Y`` the target on the gripper (target2gripper). Its residual is ``r_i = log(C_i_obs^-1
X^-1 H_i Y)`` (rotation vector, translation) in the target's frame. Noise of the camera's
estimate ``C exp(xi)`` enters as ``-xi``; noise of the marker's pose ``G exp(eps)`` as
``Ad(M_i) eps`` with ``M_i`` the marker's frame seen from the target's, so each station's
covariance is ``S_cam + Ad(M_i) S_trk Ad(M_i)^T``. When a covariance is not given, it is
estimated from the residuals themselves (restricted maximum likelihood of variance components:
the camera's rotation about the target and about the camera's own origin and its translation;
the marker's rotation about itself and about the tracker's origin and its translation), so the
weights follow where the noise entered."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls
from scipy.spatial.transform import Rotation

from .._repr import summarised
from .hand_eye_methods import _skew


__all__ = ["PoseRefinement", "refine_from_poses", "noise_covariance"]

#: components estimated when no covariance is given: (who, what, frame)
#: (an isotropic translation is the same in every frame, so the camera's and the marker's are one)
COMPONENTS = (
    ("camera", "rotation", "target"),
    ("camera", "rotation", "camera"),
    ("camera and tracker", "translation", "target"),
    ("tracker", "rotation", "marker"),
    ("tracker", "rotation", "tracker"),
)
MAX_ITERATIONS = 100
#: convergence: every step below this fraction of the parameter's standard deviation, and the
#: stations' covariances moving by less than this fraction, twice in a row
STEP_OF_SD, WEIGHT_CHANGE = 1e-3, 1e-3


@summarised
@dataclass(frozen=True)
class PoseRefinement:
    """``x`` the 4x4 X, ``y`` the 4x4 target pose (eye in hand: TargetToTracker; eye to hand:
    TargetToMarker), ``covariance`` (12, 12) of both (X's rotation vector in rad and
    translation, then Y's, each a right perturbation ``X exp(d)``), ``residuals`` (N, 6) each
    station's (rotation vector, translation), ``components`` the estimated variance of each
    noise component (rad^2 or length^2; None when the covariances were given),
    ``iterations`` the Gauss-Newton steps taken."""

    x: np.ndarray
    y: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray
    components: dict | None
    iterations: int


def noise_covariance(value, name: str) -> np.ndarray:
    """A pose's noise as a (6, 6) covariance (rotation vector in rad, then translation) from
    ``(rotation sd in deg, translation sd)`` per axis or from a (6, 6) symmetric positive
    semi-definite matrix; ValueError naming ``name`` otherwise."""
    m = np.asarray(value, dtype=float)
    if m.shape == (2,):
        if not (np.isfinite(m).all() and (m >= 0).all() and m.sum() > 0):
            raise ValueError(
                f"{name} must be (rotation sd in deg, translation sd), finite, >= 0 and not both 0, got {m.tolist()}"
            )
        return np.diag([np.radians(m[0]) ** 2] * 3 + [m[1] ** 2] * 3)
    if m.shape != (6, 6):
        raise ValueError(
            f"{name} must be (rotation sd in deg, translation sd) or a (6, 6) covariance, got shape {m.shape}"
        )
    if (
        not np.isfinite(m).all()
        or np.abs(m - m.T).max() > 1e-9 * max(np.abs(m).max(), 1e-300)
        or np.linalg.eigvalsh(m).min() < -1e-12 * np.abs(m).max()
        or np.trace(m) <= 0
    ):
        raise ValueError(f"{name} must be a finite symmetric positive semi-definite (6, 6) covariance, not zero")
    return m


def _adjoint(m: np.ndarray) -> np.ndarray:
    """(..., 6, 6) adjoints of (..., 4, 4) rigid transforms for twists (rotation, translation)."""
    r, t = m[..., :3, :3], m[..., :3, 3]
    out = np.zeros(m.shape[:-2] + (6, 6))
    out[..., :3, :3] = r
    out[..., 3:, 3:] = r
    out[..., 3:, :3] = _skew(t) @ r
    return out


def _exp(p: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transforms [R(rotation vector), translation] of (..., 6) parameters
    (Rodrigues' formula; no checks: internal)."""
    w = p[..., :3]
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    k = _skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    out = np.zeros(p.shape[:-1] + (4, 4))
    out[..., :3, :3] = np.eye(3) + a * k + b * (k @ k)
    out[..., :3, 3] = p[..., 3:]
    out[..., 3, 3] = 1.0
    return out


def _inv(m: np.ndarray) -> np.ndarray:
    """Inverses of rigid (..., 4, 4) transforms (no checks: internal products of checked poses)."""
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _residuals(x, y, h, c_inv) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) residuals (rotation vector, translation) and the (N, 4, 4) transforms they are of."""
    e = c_inv @ _inv(x) @ h @ y
    return np.concatenate([Rotation.from_matrix(e[:, :3, :3]).as_rotvec(), e[:, :3, 3]], axis=1), e


def _jacobian(x, y, c_inv, r, e) -> np.ndarray:
    """(N, 6, 12) derivatives of the residuals by right perturbations of X and Y: E(dx, dy) =
    exp(-Ad(C^-1) dx) exp(Ad(E) dy) E, and a left perturbation u of E changes its rotation
    vector phi by Jl(phi)^-1 u_rot and its translation t by u_trans - [t]x u_rot."""
    phi = r[:, :3]
    theta = np.linalg.norm(phi, axis=1)
    k = _skew(phi)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    coef = np.where(small, 1.0 / 12.0, 1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    d = np.zeros((len(r), 6, 6))
    d[:, :3, :3] = np.eye(3) - 0.5 * k + coef[:, None, None] * (k @ k)
    d[:, 3:, :3] = -_skew(r[:, 3:])
    d[:, 3:, 3:] = np.eye(3)
    out = np.empty((len(r), 6, 12))
    out[:, :, :6] = -d @ _adjoint(c_inv)
    out[:, :, 6:] = d @ _adjoint(e)
    return out


def _frames(x, y, h, c, eye_in_hand: bool):
    """Per station the transforms mapping the camera's and the marker's noise into the
    residual: (camera frame seen from the target's, marker frame from the target's, tracker
    frame from the target's)."""
    hy_inv = _inv(h @ y)
    y_inv = np.broadcast_to(_inv(y), hy_inv.shape)
    marker, tracker = (hy_inv, y_inv) if eye_in_hand else (y_inv, hy_inv)
    return _inv(c), marker, tracker


def _components(x, y, h, c, eye_in_hand: bool) -> np.ndarray:
    """(N, 6, 6, 6) each station's covariance of each unit component of COMPONENTS."""
    camera, marker, tracker = _frames(x, y, h, c, eye_in_hand)
    rot, trans = np.diag([1.0, 1, 1, 0, 0, 0]), np.diag([0.0, 0, 0, 1, 1, 1])
    n = len(c)
    out = np.empty((n, len(COMPONENTS), 6, 6))
    for k, (_, what, frame) in enumerate(COMPONENTS):
        unit = rot if what == "rotation" else trans
        ad = {
            "target": np.broadcast_to(np.eye(6), (n, 6, 6)),
            "camera": _adjoint(camera),
            "marker": _adjoint(marker),
            "tracker": _adjoint(tracker),
        }[frame]
        out[:, k] = ad @ unit @ np.swapaxes(ad, 1, 2)
    return out


def _reml_components(w, q, jw, normal, r) -> np.ndarray:
    """One Fisher-scoring step of the restricted maximum likelihood of the variance components
    (in its linear form, Koch's and Foerstner's: F s = b with F_kl = tr(P Q_k P Q_l) and b_k =
    r^T W Q_k W r, P = W - W J N^-1 J^T W the projection of the residuals), non-negative;
    every sum station by station (P's blocks are never formed)."""
    inv_n = np.linalg.inv(normal)
    u = np.swapaxes(jw, 1, 2)  # (N, 6, 12): W J per station
    wr = np.einsum("nab,nb->na", w, r)
    kk = q.shape[1]
    wq = w[:, None] @ q  # (N, K, 6, 6): W Q_k per station
    ut = np.swapaxes(u, 1, 2)[:, None]  # (N, 1, 12, 6)
    utq = ut @ q  # (N, K, 12, 6): U^T Q_k
    a = (utq @ u[:, None]).sum(axis=0)  # (K, 12, 12): U^T Q_k U summed
    wqu = wq @ u[:, None]  # (N, K, 6, 12): W Q_k U
    f = np.empty((kk, kk))
    for k in range(kk):
        for m in range(k, kk):
            first = np.einsum("nab,nba->", wq[:, k], wq[:, m])
            cross = np.trace((utq[:, m] @ wqu[:, k]).sum(axis=0) @ inv_n)  # U^T Q_m W Q_k U N^-1
            third = np.trace(inv_n @ a[k] @ inv_n @ a[m])
            f[k, m] = f[m, k] = first - 2.0 * cross + third
    b = np.einsum("na,nkab,nb->k", wr, q, wr)
    scale = np.sqrt(np.clip(np.diag(f), 1e-300, None))
    sol, _ = nnls(f / scale[:, None] / scale[None, :], b / scale)
    return sol / scale


def _given(x, y, h, c, eye_in_hand: bool, camera: np.ndarray, tracker: np.ndarray) -> np.ndarray:
    """(N, 6, 6) each station's covariance from the given covariances of the camera's estimate
    (in the target's frame) and of the marker's pose (in the marker's frame)."""
    _, marker, _ = _frames(x, y, h, c, eye_in_hand)
    ad = _adjoint(marker)
    return camera + ad @ tracker @ np.swapaxes(ad, 1, 2)


def _start_y(x, h, c) -> np.ndarray:
    """The target's pose from X: the mean of H_i^-1 X C_i."""
    ys = _inv(h) @ x @ c
    out = np.eye(4)
    out[:3, :3] = Rotation.from_matrix(ys[:, :3, :3]).mean().as_matrix()
    out[:3, 3] = ys[:, :3, 3].mean(axis=0)
    return out


def refine_from_poses(
    g: np.ndarray,
    c: np.ndarray,
    x0: np.ndarray,
    eye_in_hand: bool = True,
    camera: np.ndarray | None = None,
    tracker: np.ndarray | None = None,
) -> PoseRefinement:
    """X (and the target's pose) by maximum likelihood from marker poses ``g`` (N, 4, 4)
    (gripper2base), the camera's target poses ``c`` (N, 4, 4) (target2cam) and a start ``x0``;
    ``camera`` / ``tracker`` (6, 6) the covariances of their noise (see the module), estimated
    from the residuals when both are None; with one given, the other is taken as zero."""
    h = _inv(g) if eye_in_hand else g
    c_inv = _inv(c)
    x, y = x0.copy(), _start_y(x0, h, c)
    estimate = camera is None and tracker is None
    if not estimate:
        camera = np.zeros((6, 6)) if camera is None else camera
        tracker = np.zeros((6, 6)) if tracker is None else tracker
    r, e = _residuals(x, y, h, c_inv)
    # the components start equal in their effect, at the start's residual level
    s = np.full(len(COMPONENTS), max(float(np.mean(r**2)), 1e-24))
    q = _components(x, y, h, c, eye_in_hand)
    s /= np.array([max(np.trace(q[:, k], axis1=1, axis2=2).mean(), 1e-300) for k in range(len(COMPONENTS))]) / 6
    converged_steps, iterations = 0, 0
    for iterations in range(1, MAX_ITERATIONS + 1):  # noqa: B007 (the count is reported after the loop)
        if estimate:
            q = _components(x, y, h, c, eye_in_hand)
            sigma = np.einsum("k,nkij->nij", s, q)
        else:
            sigma = _given(x, y, h, c, eye_in_hand, camera, tracker)
        sigma = sigma + 1e-15 * np.trace(sigma, axis1=1, axis2=2).mean() * np.eye(6)
        w = np.linalg.inv(sigma)
        j = _jacobian(x, y, c_inv, r, e)
        jw = np.swapaxes(j, 1, 2) @ w  # (N, 12, 6)
        normal = np.einsum("nab,nbc->ac", jw, j)
        step = -np.linalg.solve(normal, np.einsum("nab,nb->a", jw, r))
        x, y = x @ _exp(step[:6]), y @ _exp(step[6:])
        r, e = _residuals(x, y, h, c_inv)
        if estimate:
            new = _reml_components(w, q, jw, normal, r)
            # how much the stations' covariances moved, against their size; no component quite
            # zero (the weights stay finite)
            sizes = np.trace(q, axis1=2, axis2=3).mean(axis=0)
            if not float((new * sizes).max()) > 0:  # an exact fit: the weights stay
                new = s
            new = np.maximum(new, 1e-8 * float((new * sizes).max()) / sizes)
            change = float(np.abs(new - s) @ sizes / max(float(s @ sizes), 1e-300))
            s = new
        else:
            change = 0.0
        # converged when a step moves X and Y by less than a thousandth of their uncertainty
        small = bool(np.all(np.abs(step) <= STEP_OF_SD * np.sqrt(np.diag(np.linalg.inv(normal)))))
        converged_steps = converged_steps + 1 if (small and change < WEIGHT_CHANGE) else 0
        if converged_steps >= 2:
            break
    # the covariance at the solution: (J^T W J)^-1 with the weights of the final estimate
    if estimate:
        sigma = np.einsum("k,nkij->nij", s, _components(x, y, h, c, eye_in_hand))
    else:
        sigma = _given(x, y, h, c, eye_in_hand, camera, tracker)
    sigma = sigma + 1e-15 * np.trace(sigma, axis1=1, axis2=2).mean() * np.eye(6)
    w = np.linalg.inv(sigma)
    j = _jacobian(x, y, c_inv, r, e)
    cov = np.linalg.inv(np.einsum("nba,nbc,ncd->ad", j, w, j))
    components = (
        {
            f"{who} {what} ({'about the ' + frame if what == 'rotation' else 'in the ' + frame + ' frame'})": float(v)
            for (who, what, frame), v in zip(COMPONENTS, s)
        }
        if estimate
        else None
    )
    return PoseRefinement(x, y, 0.5 * (cov + cov.T), r, components, iterations)
