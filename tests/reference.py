"""Independent NumPy references shared by the GP-layer tests: a smooth non-constant
prior mean and the squared-exponential covariance of value and gradient rows, written
out entry by entry (nothing from the library's kernel code)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class QuadraticPrior:
    """m0(x) = c0 + |x - c|^2 / (2 q): a smooth non-constant prior mean for tests."""

    centre: jax.Array
    c0: jax.Array
    q: jax.Array

    @property
    def dim(self):
        return self.centre.shape[-1]

    def mean(self, x):
        r = x - self.centre
        return self.c0 + jnp.sum(r * r, -1) / (2 * self.q)

    def gradient(self, x):
        return (x - self.centre) / self.q

    def hessian(self, x):
        eye = jnp.eye(x.shape[-1], dtype=x.dtype)
        return jnp.broadcast_to(eye / self.q, x.shape + (x.shape[-1],))


def row_covariance(a, ca, b, cb, width, sp2):
    """cov of row (a, ca) and row (b, cb): component -1 is the value f(x), e >= 0 the
    gradient component df/dx_e, under k(a, b) = sp2 exp(-|a - b|^2 / (2 w^2))."""
    r = a - b
    k = sp2 * np.exp(-r @ r / (2 * width**2))
    if ca < 0 and cb < 0:
        return k
    if ca < 0:
        return r[cb] / width**2 * k
    if cb < 0:
        return -r[ca] / width**2 * k
    return ((ca == cb) / width**2 - r[ca] * r[cb] / width**4) * k


def assert_same_pytree(a, b) -> None:
    """The two pytrees have one structure (static fields included) and bit-equal leaves
    of equal dtypes."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert np.asarray(x).dtype == np.asarray(y).dtype


def mean_traces(objects, x) -> int:
    """How often one jitted ``obj.mean(x)`` traces over ``objects`` (1: a new object of the
    same structure and shapes never recompiles)."""
    traces = []

    @jax.jit
    def mean(obj, y):
        traces.append(1)
        return obj.mean(y)

    for obj in objects:
        mean(obj, x)
    return len(traces)
