"""Angle wrapping and the paper's rotation R(θ) (world → body)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forktrack.geometry import body_to_world, rot_world_to_body, world_to_body, wrap_angle, wrap_angles


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),  # (−π, π]: +π stays
        (-math.pi, math.pi),  # −π maps to +π
        (3 * math.pi, math.pi),
        (3.2, 3.2 - 2 * math.pi),
        (-3.2, -3.2 + 2 * math.pi),
        (7.0, 7.0 - 2 * math.pi),
    ],
)
def test_wrap(a, expected):
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)
    assert wrap_angles(np.array([a]))[0] == pytest.approx(expected, abs=1e-12)


def test_wrap_range_property():
    a = np.linspace(-50, 50, 10001)
    w = wrap_angles(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-9)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-9)


def test_rotation_maps_world_to_body():
    # heading 90°: the world +y axis is the body's forward axis, world +x is the body's right (−y)
    R = rot_world_to_body(math.pi / 2)
    np.testing.assert_allclose(R @ [0.0, 1.0], [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(R @ [1.0, 0.0], [0.0, -1.0], atol=1e-15)
    bx, by = world_to_body(np.array([0.0]), np.array([1.0]), np.array([math.pi / 2]))
    np.testing.assert_allclose([bx[0], by[0]], [1.0, 0.0], atol=1e-15)
    wx, wy = body_to_world(bx, by, np.array([math.pi / 2]))
    np.testing.assert_allclose([wx[0], wy[0]], [0.0, 1.0], atol=1e-15)
