"""Closed-form kernel blocks against autodiff, finite differences and their formulas."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.kernels import (SquaredExponential, cross_covariance, cross_covariance_gradient,
                               cross_covariance_times, gram)

DIMS = [1, 2, 3]


def make(d, seed=0, width=0.7, sp2=1.3):
    rng = np.random.default_rng(seed + 10 * d)
    a = jnp.asarray(rng.normal(size=d) * 0.6)
    b = jnp.asarray(rng.normal(size=d) * 0.6)
    return SquaredExponential(jnp.asarray(width), jnp.asarray(sp2)), a, b


def fd_jacobian(f, x, h=1e-5):
    """Central finite differences of f: (d,) -> (...) ; returns (..., d)."""
    cols = []
    for i in range(x.shape[0]):
        e = jnp.zeros_like(x).at[i].set(h)
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return jnp.stack(cols, axis=-1)


@pytest.mark.parametrize("d", DIMS)
def test_value_formula(d):
    ker, a, b = make(d)
    expected = 1.3 * np.exp(-np.sum((np.asarray(a) - np.asarray(b)) ** 2) / (2 * 0.7**2))
    np.testing.assert_allclose(ker(a, b), expected, rtol=1e-14)
    np.testing.assert_allclose(ker(a, a), 1.3, rtol=1e-14)


# Each block is a derivative of k: (name, autodiff construction).
AUTODIFF = {
    "value_gradient": lambda k: jax.grad(k, argnums=1),
    "gradient_value": lambda k: jax.grad(k, argnums=0),
    "gradient_gradient": lambda k: jax.jacfwd(jax.grad(k, argnums=0), argnums=1),
    "hessian_value": lambda k: jax.hessian(k, argnums=0),
    "hessian_gradient": lambda k: jax.jacfwd(jax.hessian(k, argnums=0), argnums=1),
}


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("block", sorted(AUTODIFF))
def test_block_against_autodiff(d, block):
    ker, a, b = make(d)
    closed = getattr(ker, block)(a, b)
    auto = AUTODIFF[block](ker.value_value)(a, b)
    np.testing.assert_allclose(closed, auto, rtol=1e-8, atol=1e-14)


# Finite differences of the block of one lower order, in the argument the block adds.
FD_BASE = {
    "value_gradient": ("value_value", 1),
    "gradient_value": ("value_value", 0),
    "gradient_gradient": ("gradient_value", 1),
    "hessian_value": ("gradient_value", 0),
    "hessian_gradient": ("hessian_value", 1),
}


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("block", sorted(FD_BASE))
def test_block_against_finite_differences(d, block):
    ker, a, b = make(d)
    base, arg = FD_BASE[block]
    fn = getattr(ker, base)
    if arg == 0:
        fd = fd_jacobian(lambda x: fn(x, b), a)
    else:
        fd = fd_jacobian(lambda x: fn(a, x), b)
    np.testing.assert_allclose(getattr(ker, block)(a, b), fd, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("d", DIMS)
def test_documented_closed_forms(d):
    """The table in the module docstring, evaluated with NumPy."""
    ker, a, b = make(d)
    w2, r = 0.7**2, np.asarray(a) - np.asarray(b)
    u, k, eye = r / w2, float(ker(a, b)), np.eye(d)
    np.testing.assert_allclose(ker.value_gradient(a, b), u * k, rtol=1e-13)
    np.testing.assert_allclose(ker.gradient_gradient(a, b), (eye / w2 - np.outer(u, u)) * k, rtol=1e-13)
    np.testing.assert_allclose(ker.hessian_value(a, b), (np.outer(u, u) - eye / w2) * k, rtol=1e-13)
    sym = (np.einsum("es,t->est", eye, u) + np.einsum("et,s->est", eye, u) + np.einsum("st,e->est", eye, u))
    expected = np.einsum("e,s,t->est", u, u, u) * k - sym * k / w2
    np.testing.assert_allclose(ker.hessian_gradient(a, b), expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("d", DIMS)
def test_symmetry_and_antisymmetry(d):
    ker, a, b = make(d)
    np.testing.assert_allclose(ker(a, b), ker(b, a))
    np.testing.assert_allclose(ker.value_gradient(a, b), -ker.value_gradient(b, a))
    np.testing.assert_allclose(ker.gradient_value(a, b), ker.value_gradient(b, a))
    np.testing.assert_allclose(ker.gradient_gradient(a, b), ker.gradient_gradient(b, a).T)
    np.testing.assert_allclose(ker.gradient_gradient(a, b), ker.gradient_gradient(a, b).T)
    np.testing.assert_allclose(ker.hessian_gradient(a, b), -ker.hessian_gradient(b, a), atol=1e-15)


@pytest.mark.parametrize("d", DIMS)
def test_gram_blocks_positive_definite(d):
    rng = np.random.default_rng(d)
    pts = jnp.asarray(rng.normal(size=(12, d)))
    ker = SquaredExponential(jnp.asarray(0.8), jnp.asarray(1.0))
    g = gram(ker, pts)
    assert g.shape == (12 * (d + 1),) * 2
    np.testing.assert_allclose(g, g.T, atol=1e-15)
    assert np.linalg.eigvalsh(np.asarray(g)).min() > -1e-10
    assert np.all(np.isfinite(np.linalg.cholesky(np.asarray(g) + 1e-9 * np.eye(g.shape[0]))))
    for i in range(3):
        for j in range(3):
            blk = g[i * (d + 1):(i + 1) * (d + 1), j * (d + 1):(j + 1) * (d + 1)]
            np.testing.assert_allclose(blk, ker.joint_block(pts[i], pts[j]), rtol=1e-13, atol=1e-16)


@pytest.mark.parametrize("d", DIMS)
def test_gram_mask_and_cross_blocks(d):
    rng = np.random.default_rng(d + 5)
    pts = jnp.asarray(rng.normal(size=(6, d)))
    other = jnp.asarray(rng.normal(size=(4, d)))
    mask = jnp.asarray(rng.random((6, d + 1)) > 0.3)
    ker = SquaredExponential(jnp.asarray(0.9), jnp.asarray(0.5))
    full = gram(ker, jnp.concatenate([pts, other]))
    cross = gram(ker, pts, mask, other)
    m = np.asarray(mask).reshape(-1)
    np.testing.assert_allclose(cross, np.asarray(full)[: 6 * (d + 1), 6 * (d + 1):] * m[:, None], atol=1e-16)


@pytest.mark.parametrize("d", DIMS)
def test_cross_covariance_rows(d):
    rng = np.random.default_rng(d + 7)
    pts = jnp.asarray(rng.normal(size=(5, d)))
    queries = jnp.asarray(rng.normal(size=(3, d)))
    ker = SquaredExponential(jnp.asarray(0.6), jnp.asarray(2.0))
    kx = cross_covariance(ker, queries, pts)
    for m in range(3):
        expected = jnp.concatenate([ker.joint_block(queries[m], p)[0] for p in pts])
        np.testing.assert_allclose(kx[m], expected, rtol=1e-13)
    dk = cross_covariance_gradient(ker, queries, pts)
    auto = jax.vmap(jax.jacfwd(lambda q: cross_covariance(ker, q[None], pts)[0]))(queries)  # (M, R, d)
    np.testing.assert_allclose(dk, jnp.swapaxes(auto, 1, 2), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("d", [pytest.param(d, marks=[pytest.mark.slow] if d < max(DIMS) else []) for d in DIMS])
def test_cross_covariance_times_is_the_matrix_product_and_its_gradient(d):  # lower-d twins slow (2.5 s each)
    rng = np.random.default_rng(d + 11)
    pts = jnp.asarray(rng.normal(size=(6, d)))
    queries = jnp.asarray(rng.normal(size=(4, d)))
    w = jnp.asarray(rng.normal(size=6 * (d + 1)))
    ker = SquaredExponential(jnp.asarray(0.8), jnp.asarray(1.7))
    s, ds = cross_covariance_times(ker, queries, pts, w, centre=jnp.asarray(rng.normal(size=d)))
    np.testing.assert_allclose(s, cross_covariance(ker, queries, pts) @ w, rtol=1e-11, atol=1e-13)
    auto = jax.vmap(jax.grad(lambda q: (cross_covariance(ker, q[None], pts) @ w)[0]))(queries)
    np.testing.assert_allclose(ds, auto, rtol=1e-10, atol=1e-13)
    one = lambda q: cross_covariance_times(ker, q[None], pts, w)[0][0]  # noqa: E731
    np.testing.assert_allclose(ds[0], fd_jacobian(one, queries[0]), rtol=1e-6, atol=1e-9)


def test_kernel_is_pytree_and_vmaps_over_widths():
    widths = jnp.asarray([0.3, 0.6, 1.2])
    kers = SquaredExponential(widths, jnp.ones(3))
    a, b = jnp.zeros(2), jnp.ones(2)
    vals = jax.vmap(lambda k: k(a, b))(kers)
    np.testing.assert_allclose(vals, np.exp(-2 / (2 * np.asarray(widths) ** 2)), rtol=1e-13)
    np.testing.assert_allclose(jax.jit(lambda k: k(a, b))(SquaredExponential(widths[0], 1.0)), vals[0])


def test_float32_kept():
    ker = SquaredExponential(jnp.float32(0.5), jnp.float32(1.0))
    a = jnp.ones(3, jnp.float32)
    assert ker.gradient_gradient(a, 2 * a).dtype == jnp.float32
    assert gram(ker, jnp.ones((2, 3), jnp.float32)).dtype == jnp.float32
