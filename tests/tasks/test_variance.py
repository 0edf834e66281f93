"""Variance TV on the fingertips: closed-form Jacobian vs autodiff through MJX and finite
differences (MuJoCo C kinematics), the tangential split, targets and per-finger modes.

Compiled functions are module fixtures: the linearisation (geometric Jacobian, with the
tangential Jacobian in the same compile) and the forward-mode autodiff Jacobian compile
once each; the latter reuses ``make_kinematics(robot)`` (jacfwd through MJX), which the
kinematics tests compile as well.
"""


import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from gpjax_isp import GPISP, posterior
from gpjax_isp.robot.kinematics import (Kinematics, kinematics_jacobian,
                                  make_kinematics)
from gpjax_isp.robot.model import load_robot
from gpjax_isp.tasks.common import TaskValue
from gpjax_isp.geometry.variance_field import (explore_mask, surface_variance, tangential_variance_gradient,
                                               variance_gradient_parts, variance_targets)
from gpjax_isp.tasks.variance import linearise_variance_task, variance_task, variance_task_jacobian
from gpjax_isp.validation import cast_floats

CENTRE = np.array([0.555, 0.0, 0.10])   # 3 cm below the fingertips at the home posture
RADIUS = 0.05


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def model():
    """A GPISP from 14 points and normals on one side of a sphere under the hand."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(14, 3))
    u[:, 1] = np.abs(u[:, 1])                     # the +y half only: variance varies
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return GPISP.fit(CENTRE + RADIUS * u, u, width=0.04, bias=0.04)


@pytest.fixture(scope="module")
def configs(robot):
    rng = np.random.default_rng(1)
    return [robot.q_home] + [robot.q_home + rng.normal(scale=0.08, size=robot.n)
                             for _ in range(2)]


@pytest.fixture(scope="module")
def linearise(robot):
    """q, model, modes -> (exact linearisation, tangential Jacobian); one compile."""
    def both(q, mdl, modes):
        lin = linearise_variance_task(robot, q, mdl, modes, 2.0)
        kin, kjac = kinematics_jacobian(robot, q, spheres=False, method="geometric")
        return lin, variance_task_jacobian(robot, kin, kjac, mdl, tangential=True), kjac
    return jax.jit(both)


@pytest.fixture(scope="module")
def autodiff_jacobian(robot, model):
    """Forward-mode autodiff of the TV through the MJX forward kinematics.

    ``jax.jacfwd`` of q -> y_V(forward_kinematics(q)) by the chain rule: jacfwd of the TV
    with respect to the site positions (through the GP solve) times jacfwd of
    ``forward_kinematics`` (``make_kinematics(robot).jacobian``, the default cached
    functions, so the expensive MJX compile is shared with the kinematics tests).
    """
    fns = make_kinematics(robot)
    tv_jac = jax.jit(jax.jacfwd(
        lambda pos, z, sph, mdl: variance_task(robot, Kinematics(pos, z, sph), mdl).value))

    def jacobian(q, mdl):
        kin, jac = fns.jacobian(q)
        dy_dpos = tv_jac(kin.site_pos, kin.site_z, kin.sphere_pos, mdl)   # (3, S, 3)
        return jnp.einsum("ksa,san->kn", dy_dpos, jac.site_pos)
    return jacobian


@pytest.fixture(scope="module")
def variance_fn():
    return jax.jit(posterior.variance)


@pytest.fixture(scope="module")
def home(robot, model, configs, linearise):
    return linearise(jnp.asarray(configs[0]), model, jnp.ones(3))


def tip_positions(robot, q):
    """(3, 3) fingertip positions from MuJoCo C."""
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.coupling @ q
    mujoco.mj_kinematics(robot.mj_model, d)
    return d.site_xpos[robot.site_ids[list(robot.tip_index)]].copy()


def test_values_and_types(robot, model, configs, home, variance_fn):
    lin = home[0]
    v = np.asarray(variance_fn(model, tip_positions(robot, configs[0])))
    np.testing.assert_allclose(lin.value, v, rtol=1e-10, atol=1e-16)
    vmax = float(model.max_variance)
    assert np.all(v > 0.01 * vmax) and np.all(v < vmax)  # informative: neither end
    np.testing.assert_allclose(lin.target, vmax)
    np.testing.assert_allclose(lin.precision, 2.0)
    assert lin.jacobian.shape == (3, robot.n)
    tv = variance_task(robot, lin.kinematics, model)
    assert isinstance(tv, TaskValue) and tv.value.shape == (3,)
    np.testing.assert_allclose(tv.value, lin.value)


def test_jacobian_matches_autodiff_and_fd(robot, model, configs, linearise,
                                          autodiff_jacobian, variance_fn):
    h = 1e-6
    for q in configs:
        closed = np.asarray(linearise(jnp.asarray(q), model, jnp.ones(3))[0].jacobian)
        auto = np.asarray(autodiff_jacobian(jnp.asarray(q), model))
        scale = np.abs(auto).max()
        assert scale > 0
        np.testing.assert_allclose(closed, auto, atol=1e-9 * scale)
        fd = np.empty_like(closed)
        for j in range(robot.n):
            e = np.zeros(robot.n)
            e[j] = h
            vp = np.asarray(variance_fn(model, tip_positions(robot, q + e)))
            vm = np.asarray(variance_fn(model, tip_positions(robot, q - e)))
            fd[:, j] = (vp - vm) / (2 * h)
        np.testing.assert_allclose(closed, fd, atol=1e-5 * scale)


def test_tangential_jacobian(robot, model, configs, linearise):
    lin, tangential, kjac = linearise(jnp.asarray(configs[1]), model, jnp.ones(3))
    tips = np.asarray(robot.tip_index)
    x = np.asarray(lin.kinematics.site_pos)[tips]
    jx = np.asarray(kjac.site_pos)[tips]
    dvt = np.asarray(jax.jit(tangential_variance_gradient)(model, x))
    expected = np.einsum("ka,kan->kn", dvt, jx)
    np.testing.assert_allclose(tangential, expected, rtol=1e-10,
                               atol=1e-12 * np.abs(expected).max())
    # the tangential rows differ from the exact ones by the normal part only
    dvn = np.asarray(jax.jit(variance_gradient_parts)(model, x).normal)
    np.testing.assert_allclose(np.asarray(lin.jacobian) - tangential,
                               np.einsum("ka,kan->kn", dvn, jx), rtol=1e-9,
                               atol=1e-12 * np.abs(expected).max())


def test_targets_and_modes(robot, model, configs, linearise, home):
    vmax = float(model.max_variance)
    assert vmax == pytest.approx(0.04 ** 2)
    np.testing.assert_allclose(variance_targets(model, "explore"), [vmax] * 3)
    np.testing.assert_allclose(variance_targets(model, "exploit"), [0.0] * 3)
    np.testing.assert_allclose(variance_targets(model, ("explore", "exploit", "exploit")),
                               [vmax, 0.0, 0.0])
    np.testing.assert_allclose(variance_targets(model, [False, True, False]),
                               [0.0, vmax, 0.0])
    np.testing.assert_allclose(explore_mask(1.0), [1.0, 1.0, 1.0])
    lin = linearise(jnp.asarray(configs[0]), model, jnp.asarray([0.0, 1.0, 0.0]))[0]
    np.testing.assert_allclose(lin.target, [0.0, vmax, 0.0])
    kin = home[0].kinematics
    tv = variance_task(robot, kin, model, ["exploit", "explore", "exploit"],
                       precision=[1.0, 2.0, 3.0], sites=["tip1", "tip2", "palm"])
    np.testing.assert_allclose(tv.target, [0.0, vmax, 0.0])
    np.testing.assert_allclose(tv.precision, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(tv.value[:2], home[0].value[:2])
    np.testing.assert_allclose(tv.value[2], model.variance(kin.site_pos[0]))


def test_bad_input(robot, model, home):
    kin = home[0].kinematics
    with pytest.raises(ValueError, match="unknown variance mode"):
        variance_task(robot, kin, model, "explroe")
    with pytest.raises(ValueError, match="need 3 modes"):
        variance_task(robot, kin, model, ["explore", "exploit"])
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        variance_task(robot, kin, model, np.ones(2))
    with pytest.raises(ValueError, match="precision"):
        variance_task(robot, kin, model, precision=np.ones(4))
    with pytest.raises(ValueError, match="all 5 sites"):
        variance_task(robot, kin._replace(site_pos=kin.site_pos[:1], site_z=kin.site_z[:1]),
                      model)
    with pytest.raises(ValueError, match="unknown site"):
        variance_task(robot, kin, model, sites=["tip9"])
    with pytest.raises(ValueError, match="q must have shape"):
        linearise_variance_task(robot, np.zeros(13), model)


# ------------------------------------------------------------------ surface variance


def test_surface_variance_values_on_tips_vmap_and_float32(robot, model, linearise):
    from gpjax_isp.tasks.variance import surface_variance_values

    # Kinematics at two postures from the module's compiled linearisation: eagerly, a vmap
    # over MJX kinematics ran op by op (36 s); a jitted one compiles for 7 s.
    qs = [jnp.asarray(robot.q_home), jnp.asarray(robot.q_home) + 0.05]
    kin = jax.tree_util.tree_map(lambda *k: jnp.stack(k),
                                 *[linearise(q, model, jnp.ones(3))[0].kinematics for q in qs])
    vals = jax.jit(jax.vmap(lambda k, m: surface_variance_values(robot, k, m), in_axes=(0, None)))(kin, model)
    tips = np.asarray(kin.site_pos)[:, np.asarray(robot.tip_index)]
    value = jax.jit(surface_variance)
    np.testing.assert_allclose(np.asarray(vals), np.stack([np.asarray(value(model, t)) for t in tips]),
                               rtol=1e-12)
    m32 = cast_floats(model, jnp.float32)
    v32 = value(m32, jnp.asarray(tips[0], jnp.float32))
    assert v32.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(v32)))
    # its gradient stays finite in float32, also where the mean is flat (n = 0 far away)
    gradient = jax.jit(jax.grad(lambda y, m: surface_variance(m, y)))
    for x32 in (jnp.asarray(tips[0, 0], jnp.float32), jnp.asarray([2.0, 2.0, 2.0], jnp.float32)):
        assert bool(jnp.all(jnp.isfinite(gradient(x32, m32))))
    # float32 tolerance: the variance is a difference k(0,0) - k^T G^-1 k of O(Vmax) terms
    np.testing.assert_allclose(np.asarray(v32), np.asarray(vals[0]), atol=2e-3 * float(model.max_variance))
