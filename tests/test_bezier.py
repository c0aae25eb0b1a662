"""Tests of rabbit_hzd.bezier against scipy's Bernstein polynomials and CasADi."""
from __future__ import annotations

from math import comb

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import BPoly

from rabbit_hzd.bezier import (
    bernstein_basis,
    bezier,
    bezier_derivative,
    bezier_with_derivatives,
    derivative_coefficients,
)

DEGREES = [3, 4, 5, 6, 7]


def _alpha(M: int, m: int = 4, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed + 17 * M).normal(size=(m, M + 1))


def _bpoly(alpha: np.ndarray) -> BPoly:
    # BPoly wants c of shape (M+1, n_intervals, *value_shape).
    return BPoly(alpha.T[:, None, :], [0.0, 1.0])


@pytest.mark.parametrize("M", DEGREES)
@pytest.mark.parametrize("order", [0, 1, 2])
def test_matches_scipy_vector_s(M: int, order: int) -> None:
    alpha = _alpha(M)
    s = np.linspace(0.0, 1.0, 23)
    ref = _bpoly(alpha).derivative(order)(s) if order else _bpoly(alpha)(s)  # (n, m)
    got = bezier_derivative(alpha, s, order)
    assert got.shape == (alpha.shape[0], s.size)
    np.testing.assert_allclose(got, ref.T, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("M", DEGREES)
@pytest.mark.parametrize("order", [0, 1, 2])
def test_matches_scipy_scalar_s(M: int, order: int) -> None:
    alpha = _alpha(M, m=3, seed=1)
    poly = _bpoly(alpha).derivative(order) if order else _bpoly(alpha)
    for s in (0.0, 0.137, 0.5, 0.91, 1.0):
        got = bezier_derivative(alpha, s, order)
        assert got.shape == (3,)
        np.testing.assert_allclose(got, poly(s), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(bezier(alpha, 0.3), _bpoly(alpha)(0.3), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("M", DEGREES)
def test_endpoint_properties(M: int) -> None:
    alpha = _alpha(M, seed=2)
    np.testing.assert_allclose(bezier(alpha, 0.0), alpha[:, 0], atol=1e-14)
    np.testing.assert_allclose(bezier(alpha, 1.0), alpha[:, -1], atol=1e-14)
    np.testing.assert_allclose(bezier_derivative(alpha, 0.0), M * (alpha[:, 1] - alpha[:, 0]), atol=1e-12)
    np.testing.assert_allclose(bezier_derivative(alpha, 1.0), M * (alpha[:, -1] - alpha[:, -2]), atol=1e-12)
    np.testing.assert_allclose(
        bezier_derivative(alpha, 0.0, 2), M * (M - 1) * (alpha[:, 2] - 2 * alpha[:, 1] + alpha[:, 0]), atol=1e-11
    )


@pytest.mark.parametrize("M", [0, 1, 3, 6])
def test_bernstein_basis(M: int) -> None:
    s = np.linspace(-0.2, 1.2, 15)
    B = bernstein_basis(M, s)
    assert B.shape == (M + 1, s.size)
    np.testing.assert_allclose(B.sum(axis=0), 1.0, atol=1e-12)
    for k in range(M + 1):
        np.testing.assert_allclose(B[k], comb(M, k) * s**k * (1 - s) ** (M - k), rtol=1e-12, atol=1e-14)
    b0 = bernstein_basis(M, 0.0)
    assert b0.shape == (M + 1,)
    assert b0[0] == 1.0 and np.all(b0[1:] == 0.0)  # s^0 = 1 exactly at s = 0


def test_derivative_coefficients() -> None:
    alpha = _alpha(5)
    d1 = derivative_coefficients(alpha)
    np.testing.assert_allclose(d1, 5 * np.diff(alpha, axis=1))
    d2 = derivative_coefficients(alpha, 2)
    np.testing.assert_allclose(d2, 4 * np.diff(d1, axis=1))
    np.testing.assert_array_equal(derivative_coefficients(alpha, 0), alpha)
    # beyond the degree: the zero curve
    assert derivative_coefficients(alpha, 6).shape == (4, 1)
    np.testing.assert_array_equal(derivative_coefficients(alpha, 9), 0.0)
    np.testing.assert_array_equal(bezier_derivative(alpha, np.array([0.1, 0.7]), 6), np.zeros((4, 2)))


def test_with_derivatives() -> None:
    alpha = _alpha(6)
    h, dh, ddh = bezier_with_derivatives(alpha, 0.42)
    np.testing.assert_allclose(h, bezier(alpha, 0.42))
    np.testing.assert_allclose(dh, bezier_derivative(alpha, 0.42))
    np.testing.assert_allclose(ddh, bezier_derivative(alpha, 0.42, 2))


@pytest.mark.parametrize("M", DEGREES)
@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_casadi_matches_numpy(M: int, sym) -> None:
    alpha = _alpha(M, seed=3)
    s = sym.sym("s")
    exprs = [bezier_derivative(alpha, s, r) for r in range(3)]
    for e in exprs:
        assert e.shape == (4, 1)
        assert isinstance(e, sym)
    f = ca.Function("f", [s], exprs)
    for sv in (0.0, 0.25, 0.6, 1.0):
        outs = f(sv)
        for r, out in enumerate(outs):
            np.testing.assert_allclose(np.array(out).ravel(), bezier_derivative(alpha, sv, r), rtol=1e-12, atol=1e-10)
    # symbolic differentiation of h agrees with the derivative-coefficient identity, also at the ends
    h = exprs[0]
    g = ca.Function("g", [s], [ca.jacobian(h, s), ca.jacobian(ca.jacobian(h, s), s)])
    for sv in (0.0, 0.5, 1.0):
        d1, d2 = g(sv)
        np.testing.assert_allclose(np.array(d1).ravel(), bezier_derivative(alpha, sv), rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(np.array(d2).ravel(), bezier_derivative(alpha, sv, 2), rtol=1e-12, atol=1e-9)


def test_casadi_symbolic_alpha() -> None:
    alpha = _alpha(5, seed=4)
    A = ca.SX.sym("A", 4, 6)
    s = ca.SX.sym("s")
    f = ca.Function("f", [A, s], [bezier(A, s), bezier_derivative(A, s, 2)])
    h, ddh = f(alpha, 0.3)
    np.testing.assert_allclose(np.array(h).ravel(), bezier(alpha, 0.3), rtol=1e-13)
    np.testing.assert_allclose(np.array(ddh).ravel(), bezier_derivative(alpha, 0.3, 2), rtol=1e-12)
    # symbolic alpha at numeric phases (as in a collocation problem)
    S = np.array([0.0, 0.4, 1.0])
    Am = ca.MX.sym("A", 4, 6)
    out = bezier(Am, S)
    assert out.shape == (4, 3)
    val = ca.Function("g", [Am], [out])(alpha)
    np.testing.assert_allclose(np.array(val), bezier(alpha, S), rtol=1e-13)
    # DM coefficients with a numeric phase stay DM
    dm = bezier(ca.DM(alpha), 0.3)
    assert isinstance(dm, ca.DM) and dm.shape == (4, 1)
    np.testing.assert_allclose(np.array(dm).ravel(), bezier(alpha, 0.3), rtol=1e-13)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="alpha"):
        bezier(np.ones(4), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        bezier(np.ones((2, 3, 4)), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        bezier(np.ones((4, 0)), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        bezier_derivative(np.ones(3), 0.5)
    with pytest.raises(ValueError, match="alpha"):
        derivative_coefficients([[1.0, "x"]])
    with pytest.raises(ValueError, match=r"\bs\b"):
        bezier(np.ones((4, 3)), np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"\bs\b"):
        bezier(np.ones((4, 3)), ca.SX.sym("s", 2))
    with pytest.raises(ValueError, match="order"):
        bezier_derivative(np.ones((4, 3)), 0.5, -1)
    with pytest.raises(ValueError, match="order"):
        bezier_derivative(np.ones((4, 3)), 0.5, 1.5)
    with pytest.raises(ValueError, match="M"):
        bernstein_basis(-1, 0.5)
    with pytest.raises(TypeError, match="SX and MX"):
        bezier(ca.SX.sym("A", 4, 3), ca.MX.sym("s"))
