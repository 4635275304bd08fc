"""Closed-form solutions of A_i X = X B_i besides Park-Martin's (which is the engine's, in
rust/core/src/calib): each takes the paired motions' rotations (K, 3, 3) and translations
(K, 3) and returns X's rotation and translation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["SOLVERS"]


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def _nearest_rotation(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


def _translation(ra, ta, rb, tb, rot) -> np.ndarray:
    """t_X from (R_A - I) t_X = R_X t_B - t_A by least squares."""
    lhs = (ra - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ij,nj->ni", rot, tb) - ta).reshape(-1)
    t, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return t


def tsai(ra, ta, rb, tb):
    """Tsai and Lenz (1989): modified Rodrigues vectors P = 2 sin(theta/2) n;
    skew(P_A + P_B) P' = P_B - P_A by least squares, then P_X = 2 P' / sqrt(1 + |P'|^2)."""

    def rodrigues(r):
        rv = Rotation.from_matrix(r).as_rotvec()
        angle = np.linalg.norm(rv, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.where(angle > 0, rv / angle, 0.0)
        return 2 * np.sin(angle / 2) * n

    pa, pb = rodrigues(ra), rodrigues(rb)
    p, *_ = np.linalg.lstsq(_skew(pa + pb).reshape(-1, 3), (pb - pa).reshape(-1), rcond=None)
    px = 2 * p / np.sqrt(1 + p @ p)
    n2 = px @ px
    rot = (1 - n2 / 2) * np.eye(3) + 0.5 * (np.outer(px, px) + np.sqrt(4 - n2) * _skew(px))
    return rot, _translation(ra, ta, rb, tb, rot)


def _quaternions(r: np.ndarray) -> np.ndarray:
    """(K, 4) scalar-first unit quaternions with a non-negative scalar part."""
    q = Rotation.from_matrix(r).as_quat()[:, [3, 0, 1, 2]]
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def _left(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, -z, y], -1),
            np.stack([y, z, w, -x], -1),
            np.stack([z, -y, x, w], -1),
        ],
        -2,
    )


def _right(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, z, -y], -1),
            np.stack([y, -z, w, x], -1),
            np.stack([z, y, -x, w], -1),
        ],
        -2,
    )


def _rotation(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix()


def horaud(ra, ta, rb, tb):
    """Horaud and Dornaika (1995): q_A q_X = q_X q_B is (L(q_A) - R(q_B)) q_X = 0; q_X the
    eigenvector of sum (L - R)^T (L - R) with the least eigenvalue."""
    d = _left(_quaternions(ra)) - _right(_quaternions(rb))
    _, v = np.linalg.eigh(np.einsum("kji,kjl->il", d, d))
    rot = _rotation(v[:, 0])
    return rot, _translation(ra, ta, rb, tb, rot)


def andreff(ra, ta, rb, tb):
    """Andreff, Horaud and Espiau (2001): R_A R_X - R_X R_B = 0 and (I - R_A) t_X + R_X t_B = t_A
    are linear in (vec R_X, t_X); their joint least squares, the rotation part scaled to unit
    determinant and made orthonormal, the translation as solved."""
    k = len(ra)
    eye = np.eye(3)
    a = np.zeros((k, 12, 12))
    b = np.zeros((k, 12))
    # row-major vec: vec(R_A X) = (R_A kron I) vec X, vec(X R_B) = (I kron R_B^T) vec X
    a[:, :9, :9] = np.einsum("kij,lm->kiljm", ra, eye).reshape(k, 9, 9) - np.einsum("ij,kml->kiljm", eye, rb).reshape(
        k, 9, 9
    )
    a[:, 9:, :9] = np.einsum("ij,kl->kijl", eye, tb).reshape(k, 3, 9)
    a[:, 9:, 9:] = eye - ra
    b[:, 9:] = ta
    x, *_ = np.linalg.lstsq(a.reshape(-1, 12), b.reshape(-1), rcond=None)
    m = x[:9].reshape(3, 3)
    det = np.linalg.det(m)
    if det == 0:
        raise ValueError("Andreff's linear system gave a singular rotation; the motions do not fix X")
    return _nearest_rotation(m / np.cbrt(det)), x[9:]


def daniilidis(ra, ta, rb, tb):
    """Daniilidis (1999): the motions as unit dual quaternions; per motion the 6x8 block
    [[a - b, [a + b]x, 0, 0], [a' - b', [a' + b']x, a - b, [a + b]x]] (vector parts) times
    (q, q') is zero; q, q' from the two-dimensional null space of the stacked blocks with
    |q| = 1 and q . q' = 0."""

    def dual(r, t):
        q = _quaternions(r)
        tq = np.concatenate([np.zeros((len(t), 1)), t], axis=1)
        return q, 0.5 * np.einsum("kij,kj->ki", _right(q), tq)  # q' = (0, t) q / 2

    qa, da = dual(ra, ta)
    qb, db = dual(rb, tb)
    k = len(ra)
    s = np.zeros((k, 6, 8))
    s[:, :3, 0] = qa[:, 1:] - qb[:, 1:]
    s[:, :3, 1:4] = _skew(qa[:, 1:] + qb[:, 1:])
    s[:, 3:, 0] = da[:, 1:] - db[:, 1:]
    s[:, 3:, 1:4] = _skew(da[:, 1:] + db[:, 1:])
    s[:, 3:, 4] = s[:, :3, 0]
    s[:, 3:, 5:8] = s[:, :3, 1:4]
    _, _, vt = np.linalg.svd(s.reshape(-1, 8))
    u1, v1, u2, v2 = vt[-2, :4], vt[-2, 4:], vt[-1, :4], vt[-1, 4:]
    # lambda1 (u1, v1) + lambda2 (u2, v2): q . q' = 0 fixes s = lambda1 / lambda2, |q| = 1 the scale
    a2, a1, a0 = u1 @ v1, u1 @ v2 + u2 @ v1, u2 @ v2
    if abs(a2) > 1e-12 * (abs(a1) + abs(a0) + 1e-300):
        disc = max(a1 * a1 - 4 * a2 * a0, 0.0)
        roots = [(-a1 + np.sqrt(disc)) / (2 * a2), (-a1 - np.sqrt(disc)) / (2 * a2)]
        cands = [(r * u1 + u2, r * v1 + v2) for r in roots]
    else:  # q . q' = 0 is linear in s (or holds for (u1, v1) alone)
        cands = [(u1, v1)] + ([(-a0 / a1 * u1 + u2, -a0 / a1 * v1 + v2)] if abs(a1) > 1e-300 else [])
    q, qd = max(cands, key=lambda c: c[0] @ c[0])
    norm = np.linalg.norm(q)
    q, qd = q / norm, qd / norm
    conj = q * [1, -1, -1, -1]
    t = 2 * (_left(qd) @ conj)[1:]  # (0, t) = 2 q' q*
    return _rotation(q), t


SOLVERS = {"tsai": tsai, "horaud": horaud, "andreff": andreff, "daniilidis": daniilidis}
