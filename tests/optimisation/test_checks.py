"""Shared solver helpers: the status enums' fixed codes and their names on the host."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpjax_isp.optimisation.checks import SolverStatus, StatusCode, tree_where


def test_solver_status_codes_are_fixed():
    # Committed results carry these integers: they must never change.
    assert {m.name: int(m) for m in SolverStatus} == {
        "RUNNING": -1, "CONVERGED": 0, "MAX_ITER": 1, "NON_FINITE": 2}
    assert issubclass(SolverStatus, StatusCode) and SolverStatus.NON_FINITE == 2


def test_names_of_scalars_and_arrays():
    assert SolverStatus.names(2) == "NON_FINITE"
    assert SolverStatus.names(np.int32(0)) == "CONVERGED"
    codes = np.array([[0, 1], [2, -1]], np.int32)
    assert SolverStatus.names(codes) == [["CONVERGED", "MAX_ITER"], ["NON_FINITE", "RUNNING"]]
    assert SolverStatus.names(np.zeros((0,), int)) == []


def test_codes_survive_jit_as_int32_and_name_on_the_host():
    f = jax.jit(lambda x: jnp.where(x > 0, SolverStatus.CONVERGED, SolverStatus.NON_FINITE).astype(jnp.int32))
    out = jax.vmap(f)(jnp.array([1.0, -1.0]))
    assert out.dtype == jnp.int32
    assert SolverStatus.names(out) == ["CONVERGED", "NON_FINITE"]


def test_names_rejects_bad_codes():
    with pytest.raises(ValueError, match="codes holds values \\[7\\]"):
        SolverStatus.names(np.array([0, 7]))
    with pytest.raises(TypeError, match="codes must be integer"):
        SolverStatus.names(np.array([0.0]))


def test_tree_where_selects_leaf_by_leaf():
    a = {"x": jnp.ones(3), "n": jnp.asarray(1)}
    b = {"x": jnp.zeros(3), "n": jnp.asarray(2)}
    out = jax.jit(tree_where)(jnp.asarray(True), a, b)
    np.testing.assert_array_equal(out["x"], a["x"])
    assert int(out["n"]) == 1
    assert int(tree_where(jnp.asarray(False), a, b)["n"]) == 2
