"""Small dense linear algebra for the 1 kHz path (private): no allocation, numba-compiled.

Sizes here are tiny (n <= ~12), where LAPACK's call overhead dominates; these loops are exact
textbook algorithms (Householder QR, LU with partial pivoting) written for that case.
"""

from __future__ import annotations

import numpy as np

from rigsim._jit import kernel


@kernel
def householder_qr(A, Q, R, v):
    """A (m, k), m >= k  ->  A = Q [R_1; 0] with Q (m, m) orthogonal, R (m, k) holding R_1 on top.

    ``v`` (m,) is scratch. The last m - k columns of Q span the null space of A^T.
    """
    m, k = A.shape
    for i in range(m):
        for j in range(k):
            R[i, j] = A[i, j]
        for j in range(m):
            Q[i, j] = 1.0 if i == j else 0.0
    for j in range(k):
        norm = 0.0
        for i in range(j, m):
            norm += R[i, j] * R[i, j]
        norm = np.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if R[j, j] >= 0.0 else norm
        vnorm2 = 0.0
        for i in range(j, m):
            v[i] = R[i, j]
        v[j] -= alpha
        for i in range(j, m):
            vnorm2 += v[i] * v[i]
        if vnorm2 == 0.0:
            continue
        scale = 2.0 / vnorm2
        # R <- (I - scale v v^T) R on rows j.., columns j..
        for c in range(j, k):
            dot = 0.0
            for i in range(j, m):
                dot += v[i] * R[i, c]
            dot *= scale
            for i in range(j, m):
                R[i, c] -= dot * v[i]
        # Q <- Q (I - scale v v^T) on columns j..
        for r in range(m):
            dot = 0.0
            for i in range(j, m):
                dot += Q[r, i] * v[i]
            dot *= scale
            for i in range(j, m):
                Q[r, i] -= dot * v[i]


@kernel
def solve_upper_transposed(R, b, x):
    """x = R_1^{-T} b for the upper-triangular k x k block R_1 = R[:k, :k] (k = len(b))."""
    k = b.shape[0]
    for i in range(k):
        s = b[i]
        for j in range(i):
            s -= R[j, i] * x[j]
        x[i] = s / R[i, i]


@kernel
def lu_solve_inplace(A, b):
    """Solve A x = b in place by Gaussian elimination with partial pivoting (rows of A and b are
    swapped physically; A is overwritten by its factors, b by x); False if singular."""
    n = A.shape[0]
    for c in range(n):
        p = c
        big = abs(A[c, c])
        for r in range(c + 1, n):
            if abs(A[r, c]) > big:
                big = abs(A[r, c])
                p = r
        if big == 0.0 or not np.isfinite(big):
            return False
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            A[r, c] = f
            for j in range(c + 1, n):
                A[r, j] -= f * A[c, j]
            b[r] -= f * b[c]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= A[i, j] * b[j]
        b[i] = s / A[i, i]
    return True
