"""The generic law (Eq. 2.46) against the thesis's printed closed forms.

Outside the security sphere the exact chain rule equals the thesis's
sqrt(D) form, so Eqs. 2.29, 2.34, 2.38 and 2.50-2.53 (with the 2.53 fix,
x_o for x_j) must agree with the generic law to rounding: 1e-12 relative.

"Relative" is to the size of the terms: the numerators add k to a term of
either sign, and where the two nearly cancel the result is small while the
rounding is not. The scale is |e| (sum of |numerator terms|) / |denominator|.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmfield.laws.base import Observation
from swarmfield.laws.thesis import ThesisLaw
from swarmfield.registry import POTENTIALS

RTOL = 1e-12


def _observation(rng, n=400, with_obstacle=False):
    c = rng.uniform(0.5, 1.5, (1, n))
    b = rng.uniform(0.5, 1.5, (1, n))
    x = rng.normal(0, 3, (1, n, 3))
    # Neighbour 1.05 to 2.5 security distances away, in a random direction.
    u = rng.normal(size=(1, n, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    x_j = x + u * (c * rng.uniform(1.05, 2.5, (1, n)))[..., None]
    w = rng.normal(size=(1, n, 3))
    w /= np.linalg.norm(w, axis=2, keepdims=True)
    x_o = x + w * (b * rng.uniform(1.05, 2.5, (1, n)))[..., None]
    return Observation(
        x=x,
        v=rng.normal(0, 5, (1, n, 3)),
        v_target=rng.normal(0, 3, (1, 1, 3)),
        x_j=x_j,
        v_j=rng.normal(0, 5, (1, n, 3)),
        has_j=np.ones((1, n), bool),
        c=c,
        x_o=x_o,
        has_o=np.full((1, n), with_obstacle),
        b=b,
    )


def _law(family, k, k_r, p, obstacle="none", k_o=0.0, s=1):
    return ThesisLaw(
        k=k, repulsive=POTENTIALS.get(family), k_r=k_r, p=p, obstacle=POTENTIALS.get(obstacle), k_o=k_o, s=s
    )


def _terms(o):
    r = o.x - o.x_j
    D = (np.sum(r * r, axis=2) - o.c**2) ** 2
    dot = np.sum(r * (o.v_j - o.v), axis=2)  # (x_i - x_j).(v_j - v_i)
    return D, dot, o.v - o.v_target


def _assert_close(a, b, terms, den, e):
    scale = (sum(np.abs(t) for t in terms) / np.abs(den))[..., None] * np.linalg.norm(e, axis=-1, keepdims=True)
    err = np.abs(a - b)
    assert np.all(err <= RTOL * scale), np.max(err / scale)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_gradient_eq_2_29(p):
    rng = np.random.default_rng(1)
    o = _observation(rng)
    k, k_r = 5.0, 1.3
    D, dot, e = _terms(o)
    s = np.sqrt(D ** (2 * p + 1))
    terms, den = (k * s, 2 * p * k_r * dot), s + k_r * np.sqrt(D)
    closed = -(sum(terms) / den)[..., None] * e
    _assert_close(_law("gradient", k, k_r, p)(o).acceleration, closed, terms, den, e)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_gaussian_eq_2_34(p):
    rng = np.random.default_rng(2)
    o = _observation(rng)
    k, k_r = 5.0, 0.7
    D, dot, e = _terms(o)
    ex = np.exp(-(D**p))
    terms, den = (k, 2 * k_r * p * np.sqrt(D ** (2 * p - 1)) * ex * dot), 1 + k_r * ex
    closed = -(sum(terms) / den)[..., None] * e
    _assert_close(_law("gaussian", k, k_r, p)(o).acceleration, closed, terms, den, e)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_sinusoidal_eq_2_38(p):
    rng = np.random.default_rng(3)
    o = _observation(rng)
    k, k_r = 4.0, 1.1
    D, dot, e = _terms(o)
    arg = (np.pi / 2) / (1 + D**p)
    terms = (k, k_r * np.pi * p * np.sqrt(D ** (2 * p - 1)) / (1 + D**p) ** 2 * np.cos(arg) * dot)
    den = 1 + k_r * np.sin(arg)
    closed = -(sum(terms) / den)[..., None] * e
    _assert_close(_law("sinusoidal", k, k_r, p)(o).acceleration, closed, terms, den, e)


@pytest.mark.parametrize("p,s", [(1, 2), (2, 1), (1, 1)])
def test_obstacle_eqs_2_50_to_2_53(p, s):
    rng = np.random.default_rng(4)
    o = _observation(rng, with_obstacle=True)
    k, k_r, k_o = 6.0, 4.0, 2.0
    D, dot, e = _terms(o)
    r_o = o.x - o.x_o
    B = (np.sum(r_o * r_o, axis=2) - o.b**2) ** 2
    dot_o = np.sum(r_o * (0.0 - o.v), axis=2)  # (x_i - x_o).(v_o - v_i), v_o = 0 (Eq. 2.53 fixed)
    argD = (np.pi / 2) / (1 + D**p)
    argB = (np.pi / 2) / (1 + B**s)
    num1 = k
    num2 = k_r * np.pi * p * np.sqrt(D ** (2 * p - 1)) / (1 + D**p) ** 2 * np.cos(argD) * dot
    num3 = k_o * np.pi * s * np.sqrt(B ** (2 * s - 1)) / (1 + B**s) ** 2 * np.cos(argB) * dot_o
    den = 1 + k_r * np.sin(argD) + k_o * np.sin(argB)
    closed = -((num1 + num2 + num3) / den)[..., None] * e
    law = _law("sinusoidal", k, k_r, p, obstacle="sinusoidal", k_o=k_o, s=s)
    _assert_close(law(o).acceleration, closed, (num1, num2, num3), den, e)


def test_no_repulsion_is_q_guidance_eq_2_17():
    rng = np.random.default_rng(5)
    o = _observation(rng)
    out = _law("none", 5.0, 1.0, 1)(o)
    np.testing.assert_array_equal(out.acceleration, -5.0 * (o.v - o.v_target))


def test_inside_the_sphere_uses_the_exact_derivative():
    """Inside the sphere dD/dt = 4 q r.(v_i - v_j) with q < 0, not the thesis's 4 sqrt(D) r.(v_i - v_j)."""
    o = Observation(
        x=np.array([[[0.0, 0, 0]]]),
        v=np.array([[[1.0, 0, 0]]]),
        v_target=np.zeros((1, 1, 3)),
        x_j=np.array([[[0.5, 0, 0]]]),
        v_j=np.zeros((1, 1, 3)),
        has_j=np.ones((1, 1), bool),
        c=np.ones((1, 1)),
        x_o=np.zeros((1, 1, 3)),
        has_o=np.zeros((1, 1), bool),
        b=np.ones((1, 1)),
    )
    out = _law("gaussian", 5.0, 1.0, 1)(o)
    q = 0.25 - 1.0
    D = q * q
    dD = 4 * q * (-0.5 * 1.0)  # r = (-0.5, 0, 0), v_i - v_j = (1, 0, 0)
    assert out.dV_r[0, 0] == pytest.approx(-np.exp(-D) * dD, rel=1e-14)
    assert dD > 0  # approaching inside the sphere *increases* D: V_r falls


def test_printed_chain_rule_equals_exact_outside_and_flips_inside():
    """controller.chain_rule: printed uses 4 sqrt(D) = 4|q|: the same outside the sphere, sign-flipped inside."""
    rng = np.random.default_rng(8)
    o = _observation(rng)
    exact = _law("sinusoidal", 5.0, 1.0, 1)
    printed = ThesisLaw(
        k=5.0,
        repulsive=POTENTIALS.get("sinusoidal"),
        k_r=1.0,
        p=1,
        obstacle=POTENTIALS.get("none"),
        k_o=0.0,
        s=1,
        chain_rule="printed",
    )
    np.testing.assert_array_equal(exact(o).dV_r, printed(o).dV_r)
    inside = Observation(
        x=np.zeros((1, 1, 3)),
        v=np.array([[[1.0, 0, 0]]]),
        v_target=np.zeros((1, 1, 3)),
        x_j=np.array([[[0.5, 0, 0]]]),
        v_j=np.zeros((1, 1, 3)),
        has_j=np.ones((1, 1), bool),
        c=np.ones((1, 1)),
        x_o=np.zeros((1, 1, 3)),
        has_o=np.zeros((1, 1), bool),
        b=np.ones((1, 1)),
    )
    assert exact(inside).dV_r[0, 0] == pytest.approx(-printed(inside).dV_r[0, 0], rel=1e-14)
