"""The small compiled linear algebra (rigsim.numerics.linalg) against numpy.linalg on random matrices."""

from __future__ import annotations

import numpy as np
import pytest

from rigsim.numerics.linalg import householder_qr, lu_solve_inplace, qr_apply, qr_null_basis, qr_particular

SHAPES = [(7, 5), (4, 2), (9, 5), (5, 5), (3, 1)]


def _factor(A):
    R = A.copy()
    h = np.zeros((2, A.shape[1]))
    householder_qr(R, h)
    return R, h


def _q(R, h):
    """The explicit Q, column by column."""
    n = R.shape[0]
    Q = np.zeros((n, n))
    for c in range(n):
        col = np.zeros(n)
        col[c] = 1.0
        qr_apply(R, h, col)
        Q[:, c] = col
    return Q


@pytest.mark.parametrize("shape", SHAPES)
def test_qr_reproduces_the_matrix_with_an_orthogonal_q(shape):
    rng = np.random.default_rng(sum(shape))
    A = rng.standard_normal(shape)
    R, h = _factor(A)
    k = shape[1]
    Q = _q(R, h)
    R1 = np.triu(R[:k])
    np.testing.assert_allclose(Q.T @ Q, np.eye(shape[0]), atol=1e-14)
    np.testing.assert_allclose(Q[:, :k] @ R1, A, atol=1e-13)
    # the same R_1 as LAPACK up to the signs of its rows
    R_np = np.linalg.qr(A, mode="r")
    np.testing.assert_allclose(np.abs(R1), np.abs(R_np), atol=1e-13)


@pytest.mark.parametrize("shape", SHAPES)
def test_null_basis_is_orthonormal_and_annihilates_the_rows(shape):
    rng = np.random.default_rng(10 + sum(shape))
    A = rng.standard_normal(shape)
    n, k = shape
    R, h = _factor(A)
    Z = np.zeros((n - k, n))
    qr_null_basis(R, h, Z)
    np.testing.assert_allclose(Z @ Z.T, np.eye(n - k), atol=1e-14)
    np.testing.assert_allclose(Z @ A, 0.0, atol=1e-14)
    # spans numpy's null space of A^T
    if n > k:
        Q_np = np.linalg.qr(A, mode="complete")[0]
        N = Q_np[:, k:]
        np.testing.assert_allclose(Z.T @ (Z @ N), N, atol=1e-13)


@pytest.mark.parametrize("shape", SHAPES)
def test_particular_solution_is_the_minimum_norm_one(shape):
    rng = np.random.default_rng(20 + sum(shape))
    A = rng.standard_normal(shape)
    b = rng.standard_normal(shape[1])
    R, h = _factor(A)
    x = np.zeros(shape[0])
    qr_particular(R, h, b, x)
    np.testing.assert_allclose(x, np.linalg.pinv(A.T) @ b, atol=1e-12)


def test_a_zero_column_leaves_an_identity_reflector():
    A = np.zeros((4, 2))
    A[:, 1] = [1.0, 2.0, 0.0, -1.0]
    R, h = _factor(A)
    assert h[1, 0] == 0.0
    Z = np.zeros((2, 4))
    qr_null_basis(R, h, Z)
    np.testing.assert_allclose(Z @ Z.T, np.eye(2), atol=1e-14)
    np.testing.assert_allclose(Z @ A, 0.0, atol=1e-14)


def test_lu_solve_matches_numpy_and_refuses_singular():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((6, 6))
    b = rng.standard_normal(6)
    A2, x = A.copy(), b.copy()
    assert lu_solve_inplace(A2, x)
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-12)
    S = np.ones((3, 3))
    assert not lu_solve_inplace(S, np.ones(3))
