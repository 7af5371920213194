"""The symmetric-definite generalized eigenproblem ``K phi = w2 M phi`` with numpy alone.

``scipy.linalg.eigh(K, M)`` solves it, but importing ``scipy.linalg`` costs about a quarter of a
second of start-up (it pulls in SciPy's array-API layer), a fifth of ``vbi-ros simulate``, which
needs nothing else from SciPy. The reduction is LAPACK's own (``dsygv``): with the Cholesky factor
``M = L L^T``, ``A = L^-1 K L^-T`` is symmetric with the same eigenvalues, and ``phi = L^-T v``
are mass-normalised (``phi^T M phi = I``). Matrices here are small (a beam's FEM DOFs, the
half-car's 4), so the explicit inverse of ``L`` costs nothing.
"""
from __future__ import annotations

import numpy as np


def generalized_eigh(K: np.ndarray, M: np.ndarray, eigvals_only: bool = False):
    """Eigenvalues (ascending) and, unless ``eigvals_only``, mass-normalised eigenvectors
    (columns) of ``K phi = w2 M phi`` for symmetric ``K`` and symmetric positive-definite ``M``.
    Raises ``numpy.linalg.LinAlgError`` when ``M`` is not positive definite."""
    K = np.asarray(K, dtype=float)
    L_inv = np.linalg.inv(np.linalg.cholesky(np.asarray(M, dtype=float)))
    A = L_inv @ K @ L_inv.T
    A = 0.5 * (A + A.T)                      # exact symmetry for eigh (round-off of the products)
    if eigvals_only:
        return np.linalg.eigvalsh(A)
    w2, v = np.linalg.eigh(A)
    return w2, L_inv.T @ v
