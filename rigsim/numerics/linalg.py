"""Small dense linear algebra for the 1 kHz path (private): no allocation, numba-compiled.

Sizes here are tiny (n <= ~12), where LAPACK's call overhead dominates; these loops are exact
textbook algorithms (Householder QR, LU with partial pivoting, Cholesky with forward and
backward substitution) written for that case.
"""

from __future__ import annotations

import numpy as np

from rigsim.numerics.jit import kernel


@kernel
def householder_qr(R, h):
    """In place: R = A (n, k), n >= k  ->  A = Q [R_1; 0], Q = H_0 H_1 ... H_{k-1} orthogonal.

    Q is kept implicit: R gets R_1 on and above its diagonal and the reflectors below it,
    H_j = I - h[1, j] v_j v_j^T with v_j = [0 (j); h[0, j]; R[j+1:, j]] and h (2, k). A zero
    column leaves H_j = I (h[1, j] = 0). :func:`qr_apply` multiplies by Q; the last n - k columns
    of Q span the null space of A^T (:func:`qr_null_basis`).
    """
    n, k = R.shape
    for j in range(k):
        h[0, j] = 0.0
        h[1, j] = 0.0
        norm = 0.0
        for i in range(j, n):
            norm += R[i, j] * R[i, j]
        norm = np.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if R[j, j] >= 0.0 else norm
        v0 = R[j, j] - alpha
        vnorm2 = v0 * v0
        for i in range(j + 1, n):
            vnorm2 += R[i, j] * R[i, j]
        if vnorm2 == 0.0:
            continue
        scale = 2.0 / vnorm2
        h[0, j] = v0
        h[1, j] = scale
        # R <- H_j R on rows j.., columns j+1.. (column j becomes alpha e_j, stored as v_j)
        for c in range(j + 1, k):
            dot = v0 * R[j, c]
            for i in range(j + 1, n):
                dot += R[i, j] * R[i, c]
            dot *= scale
            R[j, c] -= dot * v0
            for i in range(j + 1, n):
                R[i, c] -= dot * R[i, j]
        R[j, j] = alpha


@kernel
def qr_apply(R, h, x):
    """x <- Q x in place (x (n,)) for the implicit Q of :func:`householder_qr` (R (n, k), h)."""
    n, k = R.shape
    for j in range(k - 1, -1, -1):
        tau = h[1, j]
        if tau == 0.0:
            continue
        v0 = h[0, j]
        dot = v0 * x[j]
        for i in range(j + 1, n):
            dot += R[i, j] * x[i]
        dot *= tau
        x[j] -= dot * v0
        for i in range(j + 1, n):
            x[i] -= dot * R[i, j]


@kernel
def qr_null_basis(R, h, Z):
    """Rows of Z (n - k, n) = the last n - k columns of Q of :func:`householder_qr` (R (n, k), h):
    an orthonormal basis of the null space of A^T."""
    n, k = R.shape
    for c in range(n - k):
        z = Z[c]
        for i in range(n):
            z[i] = 0.0
        z[k + c] = 1.0
        qr_apply(R, h, z)


@kernel
def qr_particular(R, h, b, x):
    """x (n,) = Q_1 R_1^-T b (b (k,)): the minimum-norm solution of A^T x = b, A = Q [R_1; 0]."""
    n, k = R.shape
    solve_upper_transposed(R, b, x)
    for i in range(k, n):
        x[i] = 0.0
    qr_apply(R, h, x)


@kernel
def solve_upper_transposed(R, b, x):
    """x[:k] = R_1^{-T} b for the upper-triangular k x k block R_1 = R[:k, :k] (k = len(b)).

    Reads only R_1's upper triangle (the factor of :func:`householder_qr` will do)."""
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


@kernel
def cholesky_factor(A, L):
    """L L^T = A; False if A is not positive definite (column by column, one division each)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel
def forward_substitute(L, b, B, y, Y):
    """y = L^-1 b and Y[d] = L^-1 B[d] for both rows of B (2, n), in one pass (L lower triangular)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        s0 = B[0, i]
        s1 = B[1, i]
        for k in range(i):
            lik = L[i, k]
            s -= lik * y[k]
            s0 -= lik * Y[0, k]
            s1 -= lik * Y[1, k]
        inv = 1.0 / L[i, i]
        y[i] = s * inv
        Y[0, i] = s0 * inv
        Y[1, i] = s1 * inv


@kernel
def backward_substitute(L, y, x):
    """x = L^-T y (L lower triangular; x may not alias y)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
