"""Hand-eye calibration, A_i X = X B_i: the transform between a tracked marker (or a robot's
gripper) and a camera rigidly fixed to it, from motions seen by both."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from .. import transforms as tf
from .._checks import ArrayLike
from .._repr import summarised
from ._poses import tracker_poses
from ..verdict import FAILED, WEAK, Verdict, grade, judge
from .hand_eye_methods import SOLVERS
from .hand_eye_ml import noise_covariance, refine_from_poses

__all__ = ["HandEyeResult", "hand_eye", "hand_eye_from_poses"]

METHODS = ("park_martin",) + tuple(SOLVERS)
#: the least angle (deg) between the rotation axes of two motions for them to fix X
PARALLEL_DEG = 2.0
#: the verdict's thresholds: the motions' RMS rotation (deg) about the second principal axis of
#: their rotation vectors, below which they turn about (nearly) one axis and X is not
#: determined (failed) or poorly (weak); the largest motion's rotation (deg) below which the
#: motions are too small (failed) or small (weak); the mean rotation residual (deg) above which
#: the pairs disagree (weak)
MIN_SECOND_AXIS_DEG, GOOD_SECOND_AXIS_DEG = 3.0, 8.0
MIN_TURN_DEG, GOOD_TURN_DEG = 5.0, 15.0
WEAK_RESIDUAL_DEG = 1.0


@summarised
@dataclass(frozen=True)
class HandEyeResult:
    """``transform`` the 4x4 X of A_i X = X B_i (from :func:`hand_eye_from_poses`: OpenCV's
    cam2gripper, CameraToMarker); ``rotation_residuals`` (K,) the angle (deg) of each pair's
    A_i X (X B_i)^-1 and ``translation_residuals`` (K,) the length of its translation (units of
    the input); ``pairs`` (K, 2) the absolute poses each pair came from (from poses) or None;
    ``method`` the closed form it started from and ``refined`` whether the refinement followed.
    From :func:`hand_eye_from_poses` refined (its maximum-likelihood refinement): ``covariance``
    (6, 6) X's predicted covariance (a right perturbation ``X exp(d)``: rotation vector in rad,
    then translation, units of the input), ``target`` the calibration target's fitted pose
    (eye in hand TargetToTracker, eye to hand TargetToMarker) and ``noise`` the noise the
    weights came from (estimated or given); otherwise None."""

    transform: np.ndarray
    rotation_residuals: np.ndarray
    translation_residuals: np.ndarray
    pairs: np.ndarray | None = None
    method: str = "park_martin"
    refined: bool = True
    #: ok / weak / failed with its reasons (axes too close to parallel, motions too small)
    verdict: Verdict | None = None
    covariance: np.ndarray | None = None
    target: np.ndarray | None = None
    noise: dict | None = None

    @property
    def uncertainty(self) -> dict | None:
        """X's predicted error: ``rotation_deg`` and ``translation`` (units of the input), the
        root mean square of the angle and of the length of its error (the square roots of the
        traces of the covariance's blocks); None without a covariance."""
        if self.covariance is None:
            return None
        return {
            "rotation_deg": float(np.degrees(np.sqrt(np.trace(self.covariance[:3, :3])))),
            "translation": float(np.sqrt(np.trace(self.covariance[3:, 3:]))),
        }

    @property
    def parameters(self) -> dict:
        """X as six parameters: yaw, pitch, roll (deg; R = Rz(yaw) Ry(pitch) Rx(roll), the
        aerospace z-y'-x'' convention) and Tx, Ty, Tz (units of the input)."""
        yaw, pitch, roll = Rotation.from_matrix(self.transform[:3, :3]).as_euler("ZYX", degrees=True)
        tx, ty, tz = self.transform[:3, 3]
        return {
            "yaw": float(yaw),
            "pitch": float(pitch),
            "roll": float(roll),
            "tx": float(tx),
            "ty": float(ty),
            "tz": float(tz),
        }

    def table(self) -> str:
        """The six parameters and the residuals' statistics as a plain-text table."""
        p = self.parameters
        lines = [f"{'parameter':<10}{'value':>14}"] + [f"{k:<10}{v:>14.6f}" for k, v in p.items()]
        lines.append(
            f"rotation residual (deg): mean {self.rotation_residuals.mean():.6f}, max "
            f"{self.rotation_residuals.max():.6f}"
        )
        lines.append(
            f"translation residual: mean {self.translation_residuals.mean():.6f}, max "
            f"{self.translation_residuals.max():.6f}"
        )
        if self.covariance is not None:
            u = self.uncertainty
            lines.append(
                f"predicted error (RMS): rotation {u['rotation_deg']:.6f} deg, translation {u['translation']:.6f}"
            )
        return "\n".join(lines)


def hand_eye(a: ArrayLike, b: ArrayLike, method: str = "park_martin", refine: bool = True) -> HandEyeResult:
    """X with A_i X = X B_i from paired relative motions ``a``, ``b`` (K, 4, 4). ``method``:
    ``"park_martin"`` (Park and Martin 1994: the rotation in closed form from the motions'
    rotation logarithms, then the translation by least squares), ``"tsai"`` (Tsai and Lenz
    1989, modified Rodrigues vectors), ``"horaud"`` (Horaud and Dornaika 1995, quaternions),
    ``"andreff"`` (Andreff et al. 2001, rotation and translation in one linear system) or
    ``"daniilidis"`` (Daniilidis 1999, dual quaternions); all but Daniilidis's take the
    translation from (R_A - I) t_X = R_X t_B - t_A by least squares. With ``refine`` a joint
    nonlinear least squares of rotation and translation over all pairs follows (the same from
    every start; rotation residuals weighted by the motions' translation scale; in the engine).
    Relative motions alone do not say where the noise entered, so this refinement can lose to
    the best closed form; with the absolute poses, :func:`hand_eye_from_poses` refines by
    maximum likelihood and does not (benches/hand_eye.py). ValueError when the
    motions rotate about (nearly) parallel axes, which leaves X undetermined, naming the
    pairs."""
    return _hand_eye(a, b, method, refine, None)


def _check_axes(alpha: np.ndarray, pairs: np.ndarray | None) -> None:
    """ValueError unless at least two motions rotate, about axes not all (nearly) parallel;
    ``alpha`` (K, 3) the motions' rotation vectors, the message names the pairs."""
    turn = np.linalg.norm(alpha, axis=1)

    def label(k):
        return f"{k}" if pairs is None else f"{k} (poses {pairs[k][0]}, {pairs[k][1]})"

    moving = turn > np.radians(0.5)
    if moving.sum() < 2:
        raise ValueError(
            f"hand-eye calibration needs at least two motions that rotate; {moving.sum()} of {len(alpha)} do"
        )
    axes = alpha[moving] / turn[moving, None]
    cos = np.abs(axes @ axes.T)
    if cos.min() > np.cos(np.radians(PARALLEL_DEG)):
        names = ", ".join(label(k) for k in np.flatnonzero(moving)[:10])
        raise ValueError(
            f"the motions rotate about (nearly) parallel axes (all within {PARALLEL_DEG} deg): X is not determined; "
            f"pairs {names}"
        )


def _hand_eye(a, b, method: str, refine: bool, pairs: np.ndarray | None) -> HandEyeResult:
    """:func:`hand_eye`, with the absolute poses each motion came from (``pairs``, (K, 2)) to
    name in messages and the result."""
    if pairs is None:  # motions from the poses are products of checked rotations already
        a, b = tracker_poses(a, "a"), tracker_poses(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"a and b must pair up, got {len(a)} and {len(b)} motions")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _check_axes(Rotation.from_matrix(a[:, :3, :3]).as_rotvec(), pairs)
    ra, ta, rb, tb = (np.ascontiguousarray(v) for v in (a[:, :3, :3], a[:, :3, 3], b[:, :3, :3], b[:, :3, 3]))
    start = None  # Park-Martin's closed form is the engine's own
    if method != "park_martin":
        start = np.eye(4)
        start[:3, :3], start[:3, 3] = SOLVERS[method](ra, ta, rb, tb)
    # the refinement (Levenberg-Marquardt, the rotation's angle scaled to a length) and the
    # residuals in the engine
    x, rot_res, trans_res = _core.hand_eye_motions(ra, ta, rb, tb, start, bool(refine))
    verdict = _verdict(Rotation.from_matrix(a[:, :3, :3]).as_rotvec(), rot_res)
    return HandEyeResult(x, rot_res, trans_res, pairs, method, bool(refine), verdict=verdict)


def _verdict(alpha: np.ndarray, rotation_residuals: np.ndarray) -> Verdict:
    turn = np.degrees(np.linalg.norm(alpha, axis=1))
    s = np.degrees(np.linalg.svd(alpha, compute_uv=False)) / np.sqrt(len(alpha))
    first, second = float(s[0]), float(s[1])
    largest = float(turn.max())
    turning = f"the motions rotate {first:.1f} deg (RMS) about one axis and {second:.1f} deg about any other"
    checks = grade(
        second,
        MIN_SECOND_AXIS_DEG,
        GOOD_SECOND_AXIS_DEG,
        f"{turning}: at least {MIN_SECOND_AXIS_DEG:g} deg (better {GOOD_SECOND_AXIS_DEG:g}) about a second axis is "
        f"needed",
        f"{turning} (better {GOOD_SECOND_AXIS_DEG:g})",
    )
    checks += grade(
        largest,
        MIN_TURN_DEG,
        GOOD_TURN_DEG,
        f"the largest motion rotates {largest:.1f} deg; at least {MIN_TURN_DEG:g} deg (better {GOOD_TURN_DEG:g}) is "
        f"needed",
        f"the largest motion rotates {largest:.1f} deg (better {GOOD_TURN_DEG:g} or more)",
    )
    mean_res = float(np.mean(rotation_residuals)) if len(rotation_residuals) else 0.0
    if mean_res > WEAK_RESIDUAL_DEG:
        checks.append((WEAK, f"the pairs disagree by {mean_res:.2f} deg on average (more than {WEAK_RESIDUAL_DEG:g})"))
    advice = {
        FAILED: "record stations that turn the marker about different axes, by tens of degrees each",
        WEAK: "add stations with larger rotations about other axes",
    }
    return judge(
        checks,
        advice,
        {
            "first_axis_deg": first,
            "second_axis_deg": second,
            "largest_rotation_deg": largest,
            "mean_rotation_residual_deg": mean_res,
        },
    )


def hand_eye_from_poses(
    marker_to_tracker: ArrayLike,
    target_to_camera: ArrayLike,
    method: str = "park_martin",
    refine: bool = True,
    setup: str = "eye_in_hand",
    camera_noise: ArrayLike | None = None,
    tracker_noise: ArrayLike | None = None,
) -> HandEyeResult:
    """Hand-eye calibration from absolute poses as OpenCV's ``calibrateHandEye`` takes them:
    ``marker_to_tracker`` (N, 4, 4) its gripper2base, ``target_to_camera`` (N, 4, 4) its
    target2cam (a calibration target fixed in the tracker's world, seen by the camera). The
    result's ``transform`` is OpenCV's cam2gripper (CameraToMarker). ``method`` the closed form
    (see :func:`hand_eye`; every pair of poses forms one motion, A = G_j^-1 G_i, B = C_j
    C_i^-1); with ``refine`` the maximum-likelihood refinement follows: X and the target's pose
    fitted to every station's observed target pose, each station weighted by the covariance of
    the noise of its two poses. ``camera_noise`` the noise of the camera's target pose (in the
    target's frame: ``C exp(xi)``) and ``tracker_noise`` of the marker's pose (in the marker's
    frame), each as (rotation sd in deg, translation sd) per axis or a (6, 6) covariance
    (rotation vector in rad^2, then translation); when neither is given both are estimated from
    the residuals (see :mod:`echovox.calibration.hand_eye_ml`), so the weights follow where the
    noise entered. The refined result carries X's predicted covariance. ``setup="eye_to_hand"``
    (the camera fixed in the world, the target on the gripper): ``marker_to_tracker`` is still
    gripper2base (MarkerToTracker; the inversion OpenCV's users make themselves is made here)
    and the result is cam2base (CameraToTracker)."""
    g = tracker_poses(marker_to_tracker, "marker_to_tracker")
    c = tracker_poses(target_to_camera, "target_to_camera")
    if len(g) != len(c):
        raise ValueError(f"marker_to_tracker and target_to_camera must pair up, got {len(g)} and {len(c)} poses")
    if len(g) < 3:
        raise ValueError(f"hand-eye calibration needs at least 3 poses, got {len(g)}")
    if setup not in ("eye_in_hand", "eye_to_hand"):
        raise ValueError(f"setup must be 'eye_in_hand' or 'eye_to_hand', got {setup!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    camera = None if camera_noise is None else noise_covariance(camera_noise, "camera_noise")
    tracker = None if tracker_noise is None else noise_covariance(tracker_noise, "tracker_noise")
    if setup == "eye_to_hand":
        g = tf.invert(g)
    pairs = np.array(list(combinations(range(len(g)), 2)))
    start = None
    if method == "park_martin":
        # the closed form in the engine: pairs, Park-Martin, residuals
        try:
            x, rot_res, trans_res, alpha = _core.hand_eye_poses(g, c, False)
        except ValueError:
            pass  # degenerate motions: the checks below name them
        else:
            _check_axes(alpha, pairs)
            start = HandEyeResult(x, rot_res, trans_res, pairs, method, False, verdict=_verdict(alpha, rot_res))
    a, b = _motions(g, c, pairs)
    if start is None:
        start = _hand_eye(a, b, method, False, pairs)  # the closed form and its checks
    if not refine:
        return start
    # the marker's own pose (gripper2base) is what the tracker measured, whichever the setup
    fit = refine_from_poses(
        tf.invert(g) if setup == "eye_to_hand" else g, c, start.transform, setup == "eye_in_hand", camera, tracker
    )
    x, rot_res, trans_res = _at(a, b, fit.x)
    noise = (
        fit.components
        if fit.components is not None
        else {
            "camera": camera.tolist() if camera is not None else None,
            "tracker": tracker.tolist() if tracker is not None else None,
        }
    )
    verdict = _verdict(Rotation.from_matrix(a[:, :3, :3]).as_rotvec(), rot_res)
    return HandEyeResult(
        x,
        rot_res,
        trans_res,
        pairs,
        method,
        True,
        verdict=verdict,
        covariance=fit.covariance[:6, :6],
        target=fit.y,
        noise=noise,
    )


def _motions(g: np.ndarray, c: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The motions of the pose pairs: A = G_j^-1 G_i, B = C_j C_i^-1."""
    i, j = pairs[:, 0], pairs[:, 1]
    return tf.invert(g[j]) @ g[i], c[j] @ tf.invert(c[i])


def _at(a: np.ndarray, b: np.ndarray, x: np.ndarray):
    """(X, rotation residuals, translation residuals) of the motions at X (in the engine)."""
    ra, ta, rb, tb = (np.ascontiguousarray(v) for v in (a[:, :3, :3], a[:, :3, 3], b[:, :3, :3], b[:, :3, 3]))
    return _core.hand_eye_motions(ra, ta, rb, tb, x, False)


def pair_residuals(
    marker_to_tracker: np.ndarray,
    target_to_camera: np.ndarray,
    pairs: np.ndarray,
    x: np.ndarray,
    setup: str = "eye_in_hand",
) -> tuple[np.ndarray, np.ndarray]:
    """Each pose pair's (rotation residual in deg, translation residual) at X, as
    :class:`HandEyeResult` reports them (the poses checked already)."""
    g = tf.invert(marker_to_tracker) if setup == "eye_to_hand" else marker_to_tracker
    _, rot_res, trans_res = _at(*_motions(g, target_to_camera, pairs), x)
    return rot_res, trans_res
