"""Hamilton quaternions ``[w, x, y, z]`` (numpy, broadcasting over leading axes).

``q`` is the body attitude in the inertial frame: ``v_I = q ⊗ v_B ⊗ q*`` and
``q̇ = ½ q ⊗ (0, ω_B)``.
"""

import numpy as np


def multiply(p, q):
    """Hamilton product ``p ⊗ q``; shapes ``(..., 4)``."""
    pw, px, py, pz = np.moveaxis(np.asarray(p, dtype=float), -1, 0)
    qw, qx, qy, qz = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], axis=-1)


def to_dcm(q):
    """Rotation matrix ``C_I<-B`` of a unit quaternion, ``(..., 4) -> (..., 3, 3)``."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def omega_matrix(w):
    """``Ω(ω)`` with ``q ⊗ (0, ω) = Ω(ω) q``, ``(..., 3) -> (..., 4, 4)``."""
    wx, wy, wz = np.moveaxis(np.asarray(w, dtype=float), -1, 0)
    zero = np.zeros_like(wx)
    return np.stack([
        np.stack([zero, -wx, -wy, -wz], -1),
        np.stack([wx, zero, wz, -wy], -1),
        np.stack([wy, -wz, zero, wx], -1),
        np.stack([wz, wy, -wx, zero], -1),
    ], axis=-2)


def from_euler_deg(roll_deg, pitch_deg, yaw_deg):
    """Unit quaternion of intrinsic z-y'-x'' Euler angles (yaw, pitch, roll) given in degrees."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg]) / 2.0
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def to_euler_deg(q):
    """``(roll, pitch, yaw)`` in degrees of a unit quaternion: the inverse of :func:`from_euler_deg`
    (pitch in [−90°, 90°])."""
    w, x, y, z = np.asarray(q, dtype=float)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return tuple(float(a) for a in np.degrees([roll, pitch, yaw]))
