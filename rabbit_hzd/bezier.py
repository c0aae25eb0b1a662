r"""Bezier polynomials in the Bernstein basis, for numpy arrays and CasADi symbols.

A Bezier polynomial of degree :math:`M` with ``m`` outputs is given by its
coefficient matrix :math:`\alpha \in \mathbb{R}^{m \times (M+1)}` (rows are
outputs, columns are coefficients):

.. math::

    h(s) = \sum_{k=0}^{M} \alpha_{:,k}\, b_{k,M}(s), \qquad
    b_{k,M}(s) = \binom{M}{k} s^k (1-s)^{M-k}.

Its derivative is again a Bezier polynomial, of degree :math:`M-1`, with the
coefficients :math:`M(\alpha_{:,k+1} - \alpha_{:,k})`, :math:`k = 0..M-1`;
applying this identity ``r`` times gives :math:`d^r h/ds^r`.  Useful endpoint
properties: :math:`h(0) = \alpha_{:,0}`, :math:`h(1) = \alpha_{:,M}`,
:math:`h'(0) = M(\alpha_{:,1} - \alpha_{:,0})`, :math:`h'(1) = M(\alpha_{:,M} - \alpha_{:,M-1})`.

One code path serves both worlds: the Bernstein basis is built with products
only (no ``pow``; :math:`s^0 = 1` exactly), which is valid for floats, numpy
arrays and CasADi ``SX``/``MX``/``DM`` expressions.

* numpy ``alpha`` and numeric ``s``: a scalar ``s`` gives an array of shape
  ``(m,)``, a 1-D array of ``n`` phases gives shape ``(m, n)``.
* any CasADi operand (``alpha`` a ``DM``/``SX``/``MX`` matrix, or ``s`` a
  ``SX``/``MX``/``DM`` scalar): the result is a CasADi matrix, ``m x 1`` for a
  scalar ``s`` (``m x n`` for a numeric 1-D ``s`` and a symbolic ``alpha``).

CasADi is imported only when a CasADi operand is actually seen, so importing
this module stays cheap.
"""
from __future__ import annotations

from math import comb
from typing import Any

import numpy as np

__all__ = [
    "bernstein_basis",
    "bezier",
    "bezier_derivative",
    "bezier_with_derivatives",
    "derivative_coefficients",
]


# ----------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------
def _is_casadi(x: Any) -> bool:
    """True for CasADi matrix types (DM, SX, MX), detected without importing casadi."""
    return type(x).__module__.split(".")[0] == "casadi"


def _casadi_kind(x: Any) -> str:
    """Return ``'SX'``, ``'MX'`` or ``'DM'`` for a CasADi matrix."""
    return type(x).__name__


def _check_alpha(alpha: Any) -> tuple[Any, int, int]:
    """Validate ``alpha``; return it (numpy float64 or CasADi) with ``(m, M + 1)``."""
    if _is_casadi(alpha):
        shape = tuple(alpha.shape)
        if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
            raise ValueError(
                f"alpha must be a coefficient matrix of shape (m, M+1) with m >= 1 and "
                f"M+1 >= 1, got a CasADi {_casadi_kind(alpha)} of shape {shape}"
            )
        return alpha, shape[0], shape[1]
    try:
        a = np.asarray(alpha, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"alpha must be a real coefficient matrix of shape (m, M+1): {exc}") from None
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(
            f"alpha must be a 2-D coefficient matrix of shape (m, M+1) with m >= 1 and "
            f"M+1 >= 1 (rows = outputs, columns = coefficients), got shape {a.shape}"
        )
    return a, a.shape[0], a.shape[1]


def _check_order(order: Any) -> int:
    """Validate a derivative order (a non-negative integer)."""
    if isinstance(order, (bool, np.bool_)) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"order must be a non-negative integer, got {order!r}")
    return int(order)


def _check_degree(M: Any) -> int:
    """Validate a Bezier degree (a non-negative integer)."""
    if isinstance(M, (bool, np.bool_)) or not isinstance(M, (int, np.integer)) or M < 0:
        raise ValueError(f"M (the Bezier degree) must be a non-negative integer, got {M!r}")
    return int(M)


def _check_s(s: Any) -> Any:
    """Validate ``s``: a CasADi scalar (returned as is) or a numeric scalar / 1-D array."""
    if _is_casadi(s):
        if tuple(s.shape) != (1, 1):
            raise ValueError(
                f"s must be a scalar (1x1) CasADi expression, got a {_casadi_kind(s)} of shape "
                f"{tuple(s.shape)}; evaluate several phases with a numeric 1-D array instead"
            )
        return s
    try:
        arr = np.asarray(s, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"s must be a real phase (scalar or 1-D array): {exc}") from None
    if arr.ndim > 1:
        raise ValueError(f"s must be a scalar or a 1-D array of phases, got shape {arr.shape}")
    return arr


def _powers(x: Any, n: int) -> list[Any]:
    """``[x^0, x^1, ..., x^n]`` by repeated multiplication; ``x^0`` is stored as ``None`` (exact 1)."""
    out: list[Any] = [None]
    for k in range(1, n + 1):
        out.append(x if k == 1 else out[-1] * x)
    return out


def _basis_terms(M: int, s: Any) -> list[Any]:
    """The Bernstein terms ``b_{k,M}(s)``, ``k = 0..M``, built from products only.

    Valid for floats, numpy arrays and CasADi expressions alike.  A term that
    is identically one (``M = 0``) is returned as the float ``1.0``.
    """
    ps = _powers(s, M)
    qs = _powers(1 - s, M)
    terms: list[Any] = []
    for k in range(M + 1):
        factors = [f for f in (ps[k], qs[M - k]) if f is not None]
        c = comb(M, k)
        if not factors:
            term: Any = float(c)
        else:
            term = factors[0] if len(factors) == 1 else factors[0] * factors[1]
            if c != 1:
                term = float(c) * term
        terms.append(term)
    return terms


def _casadi_like(value: Any, ref: Any) -> Any:
    """Convert a numeric ``value`` to a CasADi ``DM`` so it can be combined with ``ref``."""
    import casadi

    if _is_casadi(value):
        kv, kr = _casadi_kind(value), _casadi_kind(ref)
        if {kv, kr} == {"SX", "MX"}:
            raise TypeError(f"cannot mix CasADi SX and MX: alpha is {_casadi_kind(value)}, s is {_casadi_kind(ref)}")
        return value
    return casadi.DM(np.asarray(value, dtype=float))


# ----------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------
def bernstein_basis(M: int, s: Any) -> Any:
    r"""Bernstein basis polynomials of degree ``M`` at phase ``s``.

    .. math:: b_{k,M}(s) = \binom{M}{k} s^k (1-s)^{M-k}, \qquad k = 0, \dots, M.

    They are non-negative on :math:`[0, 1]` and sum to one.

    Parameters
    ----------
    M : int
        Degree, ``M >= 0``.
    s : float, array_like or casadi.SX / casadi.MX / casadi.DM
        Phase (dimensionless, normally in ``[0, 1]``; values outside are
        extrapolated).  Numeric: a scalar or a 1-D array of ``n`` phases.
        CasADi: a ``1 x 1`` expression.

    Returns
    -------
    numpy.ndarray or casadi matrix
        Shape ``(M+1,)`` for a numeric scalar ``s``, ``(M+1, n)`` for a 1-D
        ``s``; a CasADi column ``(M+1) x 1`` for a CasADi ``s``.

    Raises
    ------
    ValueError
        If ``M`` is not a non-negative integer or ``s`` has a bad shape.
    """
    M = _check_degree(M)
    s = _check_s(s)
    terms = _basis_terms(M, s)
    if _is_casadi(s):
        import casadi

        return casadi.vertcat(*terms)
    return np.stack([np.broadcast_to(np.asarray(t, dtype=float), s.shape) for t in terms])


def derivative_coefficients(alpha: Any, order: int = 1) -> Any:
    r"""Bezier coefficients of the ``order``-th derivative :math:`d^r h/ds^r`.

    One differentiation maps the degree-:math:`M` coefficients :math:`\alpha`
    to the degree-:math:`(M-1)` coefficients

    .. math:: \alpha'_{:,k} = M\,(\alpha_{:,k+1} - \alpha_{:,k}), \qquad k = 0, \dots, M-1,

    and the identity is applied ``order`` times.  Differentiating a constant
    (degree 0) curve gives the zero curve, returned as a single zero column, so
    any ``order >= 0`` is accepted (``order > M`` gives zeros).

    Parameters
    ----------
    alpha : array_like or casadi matrix, shape (m, M+1)
        Coefficient matrix (rows = outputs, columns = coefficients).
    order : int, optional
        Derivative order ``r >= 0`` (default 1; 0 returns ``alpha`` itself,
        as a float64 array for numeric input).

    Returns
    -------
    numpy.ndarray or casadi matrix
        Shape ``(m, max(M+1-r, 1))``, same kind as ``alpha``.

    Raises
    ------
    ValueError
        If ``alpha`` is not a 2-D matrix or ``order`` is not a non-negative integer.
    """
    a, _m, ncoef = _check_alpha(alpha)
    r = _check_order(order)
    for _ in range(r):
        deg = ncoef - 1
        if deg == 0:
            return 0 * a[:, 0:1]
        a = deg * (a[:, 1:] - a[:, :-1])
        ncoef = deg
    return a


def bezier(alpha: Any, s: Any) -> Any:
    r"""Evaluate the Bezier polynomial :math:`h(s) = \sum_k \alpha_{:,k} \binom{M}{k} s^k (1-s)^{M-k}`.

    Parameters
    ----------
    alpha : array_like or casadi.DM / casadi.SX / casadi.MX, shape (m, M+1)
        Coefficient matrix: ``m`` outputs (rows), degree ``M`` (``M+1`` columns).
        Units are those of the outputs (rad for joint angles).
    s : float, array_like or casadi.SX / casadi.MX / casadi.DM
        Phase (dimensionless, normally in ``[0, 1]``).  Numeric: scalar or 1-D
        array of ``n`` phases.  CasADi: a ``1 x 1`` expression.

    Returns
    -------
    numpy.ndarray or casadi matrix
        numpy ``alpha`` and numeric ``s``: shape ``(m,)`` for a scalar ``s``,
        ``(m, n)`` for a 1-D ``s``.  With any CasADi operand: a CasADi matrix
        of shape ``m x 1`` (scalar ``s``) or ``m x n`` (numeric 1-D ``s``).

    Raises
    ------
    ValueError
        If ``alpha`` or ``s`` has a bad shape (the message names the argument).
    TypeError
        If ``alpha`` and ``s`` mix CasADi ``SX`` and ``MX``.

    Examples
    --------
    >>> import numpy as np
    >>> bezier(np.array([[0.0, 1.0, 2.0]]), 0.5)
    array([1.])
    """
    a, _m, ncoef = _check_alpha(alpha)
    s = _check_s(s)
    M = ncoef - 1
    if _is_casadi(s):
        import casadi

        basis = casadi.vertcat(*_basis_terms(M, s))
        return casadi.mtimes(_casadi_like(a, s), basis)
    basis = np.stack([np.broadcast_to(np.asarray(t, dtype=float), s.shape) for t in _basis_terms(M, s)])
    if _is_casadi(a):
        import casadi

        return casadi.mtimes(a, casadi.DM(basis.reshape(M + 1, -1)))
    return a @ basis


def bezier_derivative(alpha: Any, s: Any, order: int = 1) -> Any:
    r"""Evaluate the ``order``-th phase derivative :math:`d^r h / ds^r` of a Bezier polynomial.

    Computed as the Bezier polynomial of :func:`derivative_coefficients`
    (degree :math:`M - r`), e.g. :math:`h'(s) = \sum_{k=0}^{M-1} M(\alpha_{:,k+1}-\alpha_{:,k})\, b_{k,M-1}(s)`.

    Parameters
    ----------
    alpha : array_like or casadi matrix, shape (m, M+1)
        Coefficient matrix (rows = outputs, columns = coefficients).
    s : float, array_like or casadi scalar
        Phase, as in :func:`bezier`.
    order : int, optional
        Derivative order ``r >= 0`` (default 1).  ``order = 0`` is :func:`bezier`;
        ``order > M`` gives zeros.

    Returns
    -------
    numpy.ndarray or casadi matrix
        Same shapes as :func:`bezier`; units of the outputs per unit phase^r.

    Raises
    ------
    ValueError
        Bad shape of ``alpha`` / ``s`` or a bad ``order``.
    """
    return bezier(derivative_coefficients(alpha, order), s)


def bezier_with_derivatives(alpha: Any, s: Any, max_order: int = 2) -> tuple[Any, ...]:
    r"""Evaluate :math:`h(s), h'(s), \dots, h^{(r)}(s)` in one call.

    Parameters
    ----------
    alpha : array_like or casadi matrix, shape (m, M+1)
        Coefficient matrix.
    s : float, array_like or casadi scalar
        Phase, as in :func:`bezier`.
    max_order : int, optional
        Highest derivative order ``r`` (default 2: value, first and second derivative).

    Returns
    -------
    tuple
        ``(h, dh/ds, ..., d^r h/ds^r)``, each shaped as the result of :func:`bezier`.
    """
    r = _check_order(max_order)
    a, _m, _n = _check_alpha(alpha)
    out = []
    for _ in range(r + 1):
        out.append(bezier(a, s))
        a = derivative_coefficients(a, 1)
    return tuple(out)
