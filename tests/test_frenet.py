"""Serret-Frenet errors: the inverse pair frenet_errors / pose_from_frenet, wrap_angle, and the
kinematics (1) checked against the inertial motion of the robot and its target."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.frenet import frenet_errors, frenet_rates, pose_from_frenet, wrap_angle
from agent.paths import Circle, Line, PathSet, SineCurvature
from agent.rk4 import rk4_step

PATHS = {
    "circle-ccw": Circle(1.0, 2.0, 4.0, 1, 0.5),
    "circle-cw": Circle(-2.0, 0.0, 6.0, -1, 2.0),
    "line": Line(0.5, -1.0, 2.2),
    "sine": SineCurvature(1.0, -1.0, 0.4, 0.15, 0.5, 6.0),
    "sine-lobes": SineCurvature(0.0, 0.0, -1.0, 2 * math.pi / (4 * 5.0), 0.9, 5.0),
}


def angle_diff(a, b):
    return np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))


# ---------------------------------------------------------------- inverse pair

@pytest.mark.parametrize("name", list(PATHS))
@pytest.mark.parametrize("seed", [0, 1])
def test_pose_from_frenet_inverts_frenet_errors(name, seed):
    rng = np.random.default_rng(seed)
    n = 200
    ps = PathSet([PATHS[name]] * n)
    s = rng.uniform(-60, 60, n)
    f = ps.frame(s)
    x1, y1 = rng.uniform(-8, 8, n), rng.uniform(-8, 8, n)
    psi1 = rng.uniform(-math.pi, math.pi, n)
    X, Y, psiB = pose_from_frenet(x1, y1, psi1, f)
    a, b, c = frenet_errors(X, Y, psiB, f)
    np.testing.assert_allclose(a, x1, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b, y1, rtol=0, atol=1e-11)
    np.testing.assert_allclose(c, psi1, rtol=0, atol=1e-12)
    # and the other way round, from arbitrary poses (psiB unwrapped: any real)
    X0, Y0 = rng.uniform(-30, 30, n), rng.uniform(-30, 30, n)
    psiB0 = rng.uniform(-20, 20, n)
    X2, Y2, psiB2 = pose_from_frenet(*frenet_errors(X0, Y0, psiB0, f), f)
    np.testing.assert_allclose(X2, X0, rtol=0, atol=1e-11)
    np.testing.assert_allclose(Y2, Y0, rtol=0, atol=1e-11)
    np.testing.assert_allclose(angle_diff(psiB2, psiB0), 0.0, rtol=0, atol=1e-12)


def test_frenet_errors_conventions():
    """x1 along the tangent, y1 to its left, psi1 = psiB - psiF; distance preserved."""
    ps = PathSet([Circle(0.0, 0.0, 2.0, 1, 0.0)])  # at s = 0: P = (2, 0), tangent +y
    f = ps.frame(np.array([0.0]))
    x1, y1, psi1 = frenet_errors(np.array([2.0]), np.array([1.0]), np.array([math.pi / 2]), f)
    assert (x1[0], y1[0], psi1[0]) == pytest.approx((1.0, 0.0, 0.0), abs=1e-15)
    x1, y1, psi1 = frenet_errors(np.array([1.0]), np.array([0.0]), np.array([0.0]), f)  # inside: left of ccw tangent
    assert (x1[0], y1[0], psi1[0]) == pytest.approx((0.0, 1.0, -math.pi / 2), abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(x1=st.floats(-50, 50), y1=st.floats(-50, 50), psi1=st.floats(-math.pi, math.pi, exclude_min=True),
       s=st.floats(-500, 500), name=st.sampled_from(list(PATHS)))
def test_inverse_pair_property(x1, y1, psi1, s, name):
    f = PathSet([PATHS[name]]).frame(np.array([s]))
    a, b, c = frenet_errors(*pose_from_frenet(np.array([x1]), np.array([y1]), np.array([psi1]), f), f)
    assert a[0] == pytest.approx(x1, abs=1e-10)
    assert b[0] == pytest.approx(y1, abs=1e-10)
    assert abs(angle_diff(c[0], psi1)) < 1e-12


# ---------------------------------------------------------------- wrap_angle

@pytest.mark.parametrize("a,expected", [
    (0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (-3 * math.pi, math.pi),
    (0.5 * math.pi, 0.5 * math.pi), (-0.5 * math.pi, -0.5 * math.pi), (2 * math.pi, 0.0), (-2 * math.pi, 0.0),
    (1.5 * math.pi, -0.5 * math.pi), (-1.5 * math.pi, 0.5 * math.pi), (7.0, 7.0 - 2 * math.pi),
    (-7.0, -7.0 + 2 * math.pi), (100.0, 100.0 - 32 * math.pi),
])
def test_wrap_angle_values(a, expected):
    w = wrap_angle(np.float64(a))
    assert -math.pi < w <= math.pi
    assert w == pytest.approx(expected, abs=1e-13)


def test_wrap_angle_vectorised():
    a = np.array([-10.0, -math.pi, 0.1, math.pi, 10.0])
    w = wrap_angle(a)
    assert w.shape == a.shape
    np.testing.assert_allclose(w, [-10.0 + 4 * math.pi, math.pi, 0.1, math.pi, 10.0 - 4 * math.pi], rtol=0, atol=1e-14)


@settings(max_examples=500, deadline=None)
@given(a=st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_property(a):
    w = float(wrap_angle(np.float64(a)))
    assert -math.pi < w <= math.pi
    # same angle: the difference is a whole number of turns, up to the round-off of a
    assert abs(math.sin(w) - math.sin(a)) < 1e-9 and abs(math.cos(w) - math.cos(a)) < 1e-9
    turns = (a - w) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9


def test_wrap_angle_just_above_pi():
    a = np.nextafter(np.pi, 4.0)
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi


# ---------------------------------------------------------------- kinematics (1)

def v_of(t):
    return 1.5 + 0.6 * np.sin(1.3 * t)


def sdot_of(t):
    return 1.2 + 0.4 * np.sin(2.1 * t + 0.3)


R_INPUTS = {
    "gentle": lambda t: 0.2 + 0.4 * np.cos(0.7 * t),
    "spinning": lambda t: 2.5 + 0.5 * np.sin(3.0 * t),  # psi1 wraps through +-pi several times
}


@pytest.mark.parametrize("rname", list(R_INPUTS))
@pytest.mark.parametrize("name", ["circle-ccw", "circle-cw", "line", "sine", "sine-lobes"])
def test_frenet_kinematics_match_inertial_motion(name, rname):
    ps = PathSet([PATHS[name]])
    r_of = R_INPUTS[rname]
    s0, ini = 1.7, (0.8, -1.1, 0.4)
    f0 = ps.frame(np.array([s0]))
    X0, Y0, psi0 = (q[0] for q in pose_from_frenet(*(np.array([q]) for q in ini), f0))

    def inertial(y):  # y = [X, Y, psiB, s, t]
        t = y[4]
        v = v_of(t)
        return np.array([v * np.cos(y[2]), v * np.sin(y[2]), r_of(t), sdot_of(t), 1.0]), None

    def frenet(y):  # y = [x1, y1, psi1, s, t]
        t = y[4]
        cc = ps.frame(np.array([y[3]])).cc[0]
        d = frenet_rates(y[0], y[1], y[2], v_of(t), r_of(t), sdot_of(t), cc)
        return np.array([d[0], d[1], d[2], sdot_of(t), 1.0]), None

    dt, steps = 2e-3, 2000
    a = np.array([X0, Y0, psi0, s0, 0.0])
    b = np.array([*ini, s0, 0.0])
    worst = 0.0
    for k in range(1, steps + 1):
        a, _ = rk4_step(inertial, a, dt)
        b, _ = rk4_step(frenet, b, dt)
        if k % 50 == 0:
            f = ps.frame(np.array([a[3]]))
            x1, y1, psi1 = (q[0] for q in frenet_errors(np.array([a[0]]), np.array([a[1]]), np.array([a[2]]), f))
            err = max(abs(x1 - b[0]), abs(y1 - b[1]), abs(angle_diff(psi1, b[2])))
            worst = max(worst, err)
    assert a[3] == pytest.approx(b[3], abs=1e-12)
    assert worst < 1e-10
    # the motion is not trivial: the errors travelled well away from their initial values
    assert abs(b[0] - ini[0]) + abs(b[1] - ini[1]) > 0.5


def test_frenet_rates_sign_errors_are_detected():
    """The check above is sensitive: with the curvature term of y1-dot flipped it fails by a lot."""
    ps = PathSet([PATHS["circle-ccw"]])
    f = ps.frame(np.array([0.0]))
    X0, Y0, psi0 = (q[0] for q in pose_from_frenet(np.array([0.8]), np.array([-1.1]), np.array([0.4]), f))
    dt = 1e-3
    a = np.array([X0, Y0, psi0, 0.0])
    b = np.array([0.8, -1.1, 0.4, 0.0])
    for _ in range(1000):
        a, _ = rk4_step(lambda y: (np.array([1.5 * np.cos(y[2]), 1.5 * np.sin(y[2]), 0.3, 1.2]), None), a, dt)
        b, _ = rk4_step(lambda y: (np.array([-1.2 * (1 - 0.25 * y[1]) + 1.5 * np.cos(y[2]),
                                             +0.25 * 1.2 * y[0] + 1.5 * np.sin(y[2]),  # wrong sign
                                             0.3 - 0.25 * 1.2, 1.2]), None), b, dt)
    g = ps.frame(np.array([a[3]]))
    _, y1, _ = frenet_errors(np.array([a[0]]), np.array([a[1]]), np.array([a[2]]), g)
    assert abs(y1[0] - b[1]) > 1e-3
