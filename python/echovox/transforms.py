"""Pose geometry on 4x4 homogeneous matrices, vectorised over (N, 4, 4) stacks.

Conventions: a transform ``AToB`` maps points as ``p_B = T @ p_A``; quaternions are
scalar-last ``(x, y, z, w)`` as in ``scipy.spatial.transform``; angles are radians unless a
function says ``degrees``. Every function accepts a single (4, 4) matrix or an (N, 4, 4) stack
and returns the same kind.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ._checks import as_float_array, as_poses
from ._checks import ArrayLike

__all__ = [
    "compose",
    "invert",
    "is_rigid",
    "rigidity_error",
    "from_rotvec",
    "to_rotvec",
    "from_quaternion",
    "to_quaternion",
    "from_euler",
    "to_euler",
    "translation",
    "rotation",
]

#: Default tolerance of :func:`is_rigid`: tracking files store six significant digits.
RIGID_TOLERANCE = 1e-4


def _out(stack: np.ndarray, single: bool) -> np.ndarray:
    return stack[0] if single else stack


def compose(*transforms) -> np.ndarray:
    """Matrix product ``T1 @ T2 @ ...``; stacks of equal length (or single matrices) broadcast."""
    if not transforms:
        raise ValueError("compose needs at least one transform")
    stacks = [as_poses(t, f"transforms[{i}]") for i, t in enumerate(transforms)]
    lengths = {len(s) for s, single in stacks if not single}
    if len(lengths) > 1:
        raise ValueError(f"transform stacks must have equal lengths, got {sorted(lengths)}")
    result = stacks[0][0]
    for s, _ in stacks[1:]:
        result = np.matmul(result, s)
    return _out(result, all(single for _, single in stacks))


def rigidity_error(transforms: ArrayLike) -> np.ndarray:
    """Per matrix: max |R^T R - I| plus the bottom row's deviation from [0 0 0 1]; inf for a
    reflection."""
    stack, single = as_poses(transforms, "transforms", finite=False)
    r = stack[:, :3, :3]
    err = np.abs(np.einsum("nki,nkj->nij", r, r) - np.eye(3)).max(axis=(1, 2))
    err = np.maximum(err, np.abs(stack[:, 3] - [0, 0, 0, 1]).max(axis=1))
    err = np.where(np.linalg.det(r) < 0, np.inf, err)
    err = np.where(np.all(np.isfinite(stack), axis=(1, 2)), err, np.inf)
    return err[0] if single else err


def is_rigid(transforms: ArrayLike, tol: float = RIGID_TOLERANCE):
    """Whether each matrix is a rotation plus translation (to ``tol``)."""
    return rigidity_error(transforms) <= tol


def invert(transforms: ArrayLike) -> np.ndarray:
    """Inverse of each matrix: exact ``[R^T, -R^T t]`` for rigid ones, the general affine
    inverse otherwise (e.g. ImageToProbe, which carries the pixel spacing)."""
    stack, single = as_poses(transforms, "transforms")
    rigid = rigidity_error(stack) <= RIGID_TOLERANCE
    out = np.empty_like(stack)
    a = stack[:, :3, :3]
    inv_a = np.where(rigid[:, None, None], np.swapaxes(a, 1, 2), 0.0)
    if not np.all(rigid):
        general = ~rigid
        if np.any(np.abs(stack[general, 3] - [0, 0, 0, 1]).max(axis=1) > 0):
            raise ValueError("transforms must be affine (bottom row [0, 0, 0, 1])")
        dets = np.linalg.det(a[general])
        if np.any(np.abs(dets) < 1e-300):
            raise ValueError("transforms holds a singular matrix, which has no inverse")
        inv_a[general] = np.linalg.inv(a[general])
    out[:, :3, :3] = inv_a
    out[:, :3, 3] = -np.einsum("nij,nj->ni", inv_a, stack[:, :3, 3])
    out[:, 3] = [0, 0, 0, 1]
    return _out(out, single)


def rotation(transforms: ArrayLike) -> np.ndarray:
    """The 3x3 blocks."""
    stack, single = as_poses(transforms, "transforms")
    return _out(stack[:, :3, :3].copy(), single)


def translation(transforms: ArrayLike) -> np.ndarray:
    """The translation columns, (3,) or (N, 3)."""
    stack, single = as_poses(transforms, "transforms")
    return _out(stack[:, :3, 3].copy(), single)


def _assemble(rot: Rotation, t, name: str, single: bool) -> np.ndarray:
    n = len(rot) if not rot.single else 1
    mats = rot.as_matrix().reshape(n, 3, 3)
    if t is None:
        tr = np.zeros((n, 3))
    else:
        tr = as_float_array(t, name, ndim=(1, 2)).reshape(-1, 3) if np.size(t) % 3 == 0 else None
        if tr is None or (len(tr) != n and len(tr) != 1):
            raise ValueError(f"{name} must have shape (3,) or ({n}, 3), got {np.shape(t)}")
    out = np.zeros((n, 4, 4))
    out[:, :3, :3] = mats
    out[:, :3, 3] = tr
    out[:, 3, 3] = 1.0
    return out[0] if single else out


def _rigid_rotation(transforms, name: str) -> tuple[Rotation, bool]:
    stack, single = as_poses(transforms, name)
    bad = np.flatnonzero(rigidity_error(stack) > RIGID_TOLERANCE)
    if len(bad):
        raise ValueError(f"{name}[{bad[0]}] is not a rigid transform")
    return Rotation.from_matrix(stack[:, :3, :3]), single


def from_rotvec(rotvec: ArrayLike, translation: ArrayLike | None = None) -> np.ndarray:
    """Rigid transform(s) from rotation vector(s) (axis * angle, radians) and translation(s)."""
    rv = as_float_array(rotvec, "rotvec", ndim=(1, 2))
    if rv.shape[-1] != 3:
        raise ValueError(f"rotvec must have shape (3,) or (N, 3), got {rv.shape}")
    return _assemble(Rotation.from_rotvec(rv.reshape(-1, 3)), translation, "translation", rv.ndim == 1)


def to_rotvec(transforms: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(rotation vector, translation) of rigid transform(s)."""
    rot, single = _rigid_rotation(transforms, "transforms")
    rv = rot.as_rotvec()
    t = as_poses(transforms, "transforms")[0][:, :3, 3]
    return (rv[0], t[0]) if single else (rv, t)


def from_quaternion(quaternion: ArrayLike, translation: ArrayLike | None = None) -> np.ndarray:
    """Rigid transform(s) from scalar-last unit quaternion(s) (x, y, z, w); a quaternion far
    from unit length is refused, a nearly unit one is normalised."""
    q = as_float_array(quaternion, "quaternion", ndim=(1, 2))
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion must have shape (4,) or (N, 4), got {q.shape}")
    norms = np.linalg.norm(q.reshape(-1, 4), axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > 1e-3)
    if len(bad):
        raise ValueError(f"quaternion[{bad[0]}] is not a unit quaternion (norm {norms[bad[0]]:.6g})")
    return _assemble(Rotation.from_quat(q.reshape(-1, 4)), translation, "translation", q.ndim == 1)


def to_quaternion(transforms: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(scalar-last quaternion with w >= 0, translation) of rigid transform(s)."""
    rot, single = _rigid_rotation(transforms, "transforms")
    q = rot.as_quat(canonical=True)
    t = as_poses(transforms, "transforms")[0][:, :3, 3]
    return (q[0], t[0]) if single else (q, t)


def _check_seq(seq: str) -> str:
    if not isinstance(seq, str) or len(seq) != 3 or not (set(seq) <= set("xyz") or set(seq) <= set("XYZ")):
        raise ValueError(
            f"seq must be three axes, all lower case (extrinsic, e.g. 'xyz') or all upper case "
            f"(intrinsic, e.g. 'ZYX'), got {seq!r}"
        )
    return seq


def from_euler(seq: str, angles: ArrayLike, translation: ArrayLike | None = None, degrees: bool = False) -> np.ndarray:
    """Rigid transform(s) from Euler angles about the axis sequence ``seq`` ('xyz' extrinsic,
    'XYZ' intrinsic, as in scipy), angles (3,) or (N, 3)."""
    a = as_float_array(angles, "angles", ndim=(1, 2))
    if a.shape[-1] != 3:
        raise ValueError(f"angles must have shape (3,) or (N, 3), got {a.shape}")
    rot = Rotation.from_euler(_check_seq(seq), a.reshape(-1, 3), degrees=degrees)
    return _assemble(rot, translation, "translation", a.ndim == 1)


def to_euler(transforms: ArrayLike, seq: str, degrees: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(Euler angles about ``seq``, translation) of rigid transform(s)."""
    rot, single = _rigid_rotation(transforms, "transforms")
    e = rot.as_euler(_check_seq(seq), degrees=degrees)
    t = as_poses(transforms, "transforms")[0][:, :3, 3]
    return (e[0], t[0]) if single else (e, t)
