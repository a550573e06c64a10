"""Small matrix products written as fused elementwise sums.

XLA's CPU backend runs every ``dot`` as a kernel of its own, and for the 3x3 and 6x6
products of one control step the launch costs far more than the arithmetic. A reduction is
the root of its own kernel too, so the inner dimension is unrolled: the product is a chain
of elementwise multiply-adds that fuses with its neighbours.
Numerically the same products (summation order may differ in the last bit); shapes as for
``@`` on the last two axes, with leading batch axes allowed.
"""
from __future__ import annotations

import jax.numpy as jnp


def _unrolled(terms):
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def mv(A, x):
    """``A @ x`` for ``A`` (..., m, k) and ``x`` (..., k) -> (..., m)."""
    return _unrolled([A[..., :, j] * x[..., j, None] for j in range(A.shape[-1])])


def mtv(A, x):
    """``A.T @ x`` for ``A`` (..., k, m) and ``x`` (..., k) -> (..., m)."""
    return _unrolled([A[..., j, :] * x[..., j, None] for j in range(A.shape[-2])])


def mm(A, B):
    """``A @ B`` for ``A`` (..., m, k) and ``B`` (..., k, p) -> (..., m, p)."""
    return _unrolled([A[..., :, j, None] * B[..., None, j, :] for j in range(A.shape[-1])])
