"""The log marginal likelihood of a GPISP's observations.

Notation: C capacity (points), d dimension, R the number of *observed* rows (values
and normal components; the model's unused rows are identity rows and do not count),
y the observed rows, m0 the prior mean's values and gradients at the same rows,
G = K_XX + diag(noise) + jitter, G = L L^T:

.. math::

    \\log p(y \\mid \\theta) = -\\tfrac12 (y - m_0)^T G^{-1} (y - m_0)
        - \\sum_{i \\in \\text{observed}} \\log L_{ii} - \\tfrac{R}{2} \\log 2\\pi.

The model already holds L and alpha = G^-1 (y - m0), so the value costs O(R) on top
of the factorisation. Gradients with respect to hyperparameters come from autodiff
through the factorisation of :meth:`GPISP.with_hyperparameters` (the Cholesky
factor's own derivative rule), e.g. on log scale::

    def lml(log_width):
        return log_marginal_likelihood(model.with_hyperparameters(width=jnp.exp(log_width)))

    value, slope = jax.value_and_grad(lml)(jnp.log(model.width))

Both are jit-able and vmap over a stack of models (``jax.vmap(log_marginal_likelihood)``).
A model whose factorisation failed (``model.ok`` False) gives a non-finite value.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from gpjax_isp.model import GPISP

__all__ = ["log_marginal_likelihood", "observed_rows"]

LOG_TWO_PI = math.log(2.0 * math.pi)


def observed_rows(model: GPISP) -> jax.Array:
    """R, the number of observed rows (values and normal components); () int."""
    return jnp.sum(model.mask)


def log_marginal_likelihood(model: GPISP) -> jax.Array:
    """log p(y | theta) of the held observations (module docstring); () per model.

    Args:
      model: a fitted GPISP (any capacity; unused rows do not count).

    Returns:
      () the log density of the observed rows under the GP prior with the model's
      hyperparameters, prior mean and per-observation noise.
    """
    rows = model.mask.reshape(-1)
    quadratic = model.residuals() @ model.alpha
    log_diagonal = jnp.where(rows, jnp.log(jnp.diagonal(model.cholesky)), 0.0)
    count = jnp.sum(rows).astype(model.dtype)
    return -0.5 * quadratic - jnp.sum(log_diagonal) - 0.5 * count * LOG_TWO_PI
