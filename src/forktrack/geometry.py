"""Small 2-D helpers shared by the scene, vehicle, sensors and estimator.

Frames (docs/conventions.md): world x, y on the floor, z up, yaw θ counter-clockwise from +x.
Body frame: x forward, y left. The paper's rotation R(θ) = [[cos θ, sin θ], [−sin θ, cos θ]]
maps a world vector into the body frame: v_body = R(θ) v_world.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def wrap_angle(a: float) -> float:
    """Wrap an angle [rad] to (−π, π]."""
    two_pi = 2.0 * math.pi
    w = (a + math.pi) - two_pi * math.floor((a + math.pi) / two_pi)  # in [0, 2π)
    if w <= 0.0:
        w += two_pi
    return w - math.pi


def wrap_angles(a: np.ndarray) -> np.ndarray:
    """Vectorised :func:`wrap_angle` for arrays [rad] → (−π, π]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi)
    w = np.where(w <= 0.0, w + 2.0 * np.pi, w)
    return w - np.pi


def rot_world_to_body(theta: float) -> np.ndarray:
    """The paper's R(θ) (eq. 6): maps a world-frame 2-vector into the body frame."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s], [-s, c]])


def world_to_body(vx: np.ndarray, vy: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate world vectors (vx, vy) into the body frame of heading θ: R(θ) v (element-wise)."""
    c, s = np.cos(theta), np.sin(theta)
    return c * vx + s * vy, -s * vx + c * vy


def body_to_world(bx: np.ndarray, by: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate body vectors (bx, by) into the world frame: R(θ)ᵀ b (element-wise)."""
    c, s = np.cos(theta), np.sin(theta)
    return c * bx - s * by, s * bx + c * by
