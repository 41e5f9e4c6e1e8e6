"""Rotation conversions: Euler ↔ matrix ↔ quaternion, signs, 180°, the mirror."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bmsdb.rotations import (SAGITTAL, canonical_sign, euler_to_matrix, euler_to_quaternion,
                             heading_angle, matrix_to_quaternion, mirror_quaternion,
                             quaternion_multiply, quaternion_to_matrix, remove_heading,
                             axis_quaternion)
from plain_reader import plain_quaternion

angles = arrays(np.float64, (3,), elements=st.floats(-2 * np.pi, 2 * np.pi))
orders = st.sampled_from(["xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "x", "yz"])


def same_rotation(q, p, tol=1e-12):
    return np.allclose(canonical_sign(q), canonical_sign(p), atol=tol) or \
        abs(abs(float(np.dot(q, p))) - 1.0) < tol


@settings(max_examples=300, deadline=None)
@given(angles, orders)
def test_euler_quaternion_and_matrix_agree(a, order):
    a = a[:len(order)]
    m = euler_to_matrix(a, order)
    q = euler_to_quaternion(a, order)
    np.testing.assert_allclose(quaternion_to_matrix(q), m, atol=1e-12)
    assert same_rotation(matrix_to_quaternion(m), q)


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_quaternion_matrix_round_trip_and_sign(v):
    q = v / np.linalg.norm(v)
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    assert back[0] >= 0
    np.testing.assert_allclose(np.abs(np.dot(back, q)), 1.0, atol=1e-12)
    # q and −q are one rotation
    np.testing.assert_allclose(quaternion_to_matrix(-q), quaternion_to_matrix(q), atol=1e-15)


def test_shepperd_is_stable_at_180_degrees():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(500, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for eps in (0.0, 1e-9, 1e-5):
        theta = np.pi - eps
        q = np.concatenate([np.full((500, 1), np.cos(theta / 2)), axes * np.sin(theta / 2)], 1)
        back = matrix_to_quaternion(quaternion_to_matrix(q))
        np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-14)
    # the naive w = sqrt(1 + trace)/2 is what fails here; ours matches the plain one
    m = quaternion_to_matrix(q[:20])
    for mi, qi in zip(m, matrix_to_quaternion(m)):
        np.testing.assert_allclose(qi, plain_quaternion(mi.tolist()), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_mirror_quaternion_is_sagittal_reflection_not_conjugate(v):
    q = v / np.linalg.norm(v)
    r = quaternion_to_matrix(q)
    np.testing.assert_allclose(quaternion_to_matrix(mirror_quaternion(q)), SAGITTAL @ r @ SAGITTAL,
                               atol=1e-12)
    np.testing.assert_array_equal(mirror_quaternion(mirror_quaternion(q)), q)


def test_heading_removal_takes_out_a_turn_about_the_vertical():
    rng = np.random.default_rng(2)
    q = canonical_sign(euler_to_quaternion(rng.uniform(-0.6, 0.6, (200, 3)), "xyz"))
    for phi in (0.3, -2.0, np.pi * 0.99):
        turned = quaternion_multiply(axis_quaternion("y", np.full(200, phi)), q)
        np.testing.assert_allclose(canonical_sign(remove_heading(turned)),
                                   canonical_sign(remove_heading(q)), atol=1e-12)
        delta = np.angle(np.exp(1j * (heading_angle(turned) - heading_angle(q))))
        np.testing.assert_allclose(delta, phi if phi <= np.pi else phi - 2 * np.pi, atol=1e-9)
    # the swing left has no twist about Y
    assert np.abs(remove_heading(q)[:, 2]).max() < 1e-12
