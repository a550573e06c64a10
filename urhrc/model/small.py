"""Small matrix products written as fused elementwise sums.

XLA's CPU backend runs every ``dot`` as a kernel of its own, and for the 3x3 and 6x6
products of one control step the launch costs far more than the arithmetic. Written as a
broadcast multiply and a sum, the product fuses with its neighbours into one loop kernel.
Numerically the same products (summation order may differ in the last bit); shapes as for
``@`` on the last two axes, with leading batch axes allowed.
"""
from __future__ import annotations

import jax.numpy as jnp


def mv(A, x):
    """``A @ x`` for ``A`` (..., m, k) and ``x`` (..., k) -> (..., m)."""
    return jnp.sum(A * x[..., None, :], -1)


def mtv(A, x):
    """``A.T @ x`` for ``A`` (..., k, m) and ``x`` (..., k) -> (..., m)."""
    return jnp.sum(A * x[..., :, None], -2)


def mm(A, B):
    """``A @ B`` for ``A`` (..., m, k) and ``B`` (..., k, p) -> (..., m, p)."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], -2)
