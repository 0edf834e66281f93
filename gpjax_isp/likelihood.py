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

**Cheaper gradients** (:func:`refactorised_log_marginal_likelihood`, what the
hyperparameter fitter differentiates): the same value computed from the Gram matrix
``G = model.gram_matrix()`` and the residuals r through :func:`gaussian_log_density`,
whose reverse-mode rule is the closed form (Rasmussen & Williams 2006, eq. 5.9)

.. math::

    \\frac{\\partial \\log p}{\\partial G} = \\tfrac12 (\\alpha \\alpha^T - G^{-1}),
    \\qquad \\frac{\\partial \\log p}{\\partial r} = -\\alpha,

then autodiff through the Gram assembly (elementwise in the hyperparameters). One
Cholesky factor and one inverse from it replace the transposed derivative of the
factorisation and of both triangular solves.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from gpjax_isp.model import GPISP

__all__ = ["gaussian_log_density", "log_marginal_likelihood", "observed_rows",
           "refactorised_log_marginal_likelihood"]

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


@jax.custom_vjp
def gaussian_log_density(gram: jax.Array, residual: jax.Array) -> jax.Array:
    """-r^T G^-1 r / 2 - log|G| / 2 for G (R, R) symmetric positive definite and r (R,),
    without the 2 pi term; () (non-finite when the factorisation fails). Reverse mode
    by the closed form of the module docstring."""
    value, _ = _density_forward(gram, residual)
    return value


def _density_forward(gram, residual):
    cholesky = jnp.linalg.cholesky(gram)
    alpha = jax.scipy.linalg.cho_solve((cholesky, True), residual)
    value = -0.5 * residual @ alpha - jnp.sum(jnp.log(jnp.diagonal(cholesky)))
    return value, (cholesky, alpha)


def _density_backward(saved, cotangent):
    cholesky, alpha = saved
    eye = jnp.eye(cholesky.shape[0], dtype=cholesky.dtype)
    inverse = jax.scipy.linalg.cho_solve((cholesky, True), eye)
    d_gram = 0.5 * cotangent * (jnp.outer(alpha, alpha) - inverse)
    return d_gram, -cotangent * alpha


gaussian_log_density.defvjp(_density_forward, _density_backward)


def refactorised_log_marginal_likelihood(model: GPISP) -> jax.Array:
    """:func:`log_marginal_likelihood` recomputed from ``model.gram_matrix()`` and
    ``model.residuals()`` through :func:`gaussian_log_density`; () per model.

    Equal in value (to rounding); its gradient with respect to hyperparameters (through
    :meth:`GPISP.with_hyperparameters`) costs one factorisation and one inverse. Under
    ``jax.jit`` the factor that ``with_hyperparameters`` computes is unused and removed.
    Unused rows are identity rows with zero residual: they add nothing.
    """
    count = observed_rows(model).astype(model.dtype)
    return gaussian_log_density(model.gram_matrix(), model.residuals()) - 0.5 * count * LOG_TWO_PI
