"""The explorers' shared belief settings (optimisation/exploration/belief.py): variances go to
the GPISP, standard deviations to the simulated sensor; bad values name the field."""

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.robot.environment import make_environment
from gpjax_isp.robot.model import load_robot
from gpjax_isp.optimisation.exploration.belief import BeliefConfig

POINTS = np.array([[0.5, 0.0, 0.03], [0.52, 0.01, 0.04]])
NORMALS = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])


def test_fit_and_updates_equal_the_gpisp_calls_with_the_named_variances():
    cfg = BeliefConfig(width=0.025, bias=0.035, point_noise_variance=4e-6,
                       normal_noise_variance=0.02, free_noise_variance=1e-4)
    got = cfg.fit(POINTS[:1], NORMALS[:1], capacity=6)
    want = GPISP.fit(POINTS[:1], NORMALS[:1], width=0.025, bias=0.035, point_noise=4e-6,
                     normal_noise=0.02, capacity=6)
    x = np.array([[0.51, 0.0, 0.05], [0.45, 0.05, 0.02]])
    np.testing.assert_array_equal(np.asarray(got.mean(x)), np.asarray(want.mean(x)))
    got = cfg.add_free_space(cfg.add_contacts(got, POINTS[1:], NORMALS[1:]), x, np.full(2, 0.01))
    want = want.add(POINTS[1:], NORMALS[1:], point_noise=4e-6, normal_noise=0.02)
    want = want.add(x, None, values=np.full(2, 0.01), point_noise=1e-4)
    assert int(got.count) == int(want.count) == 4
    y = x + 0.01
    np.testing.assert_array_equal(np.asarray(got.mean(y)), np.asarray(want.mean(y)))
    np.testing.assert_array_equal(np.asarray(got.variance(y)), np.asarray(want.variance(y)))


def test_sensor_gets_the_standard_deviations():
    robot = load_robot()
    env = make_environment("small", (0.45, -0.3), robot=robot)
    world = BeliefConfig(sensor_point_noise_std=2e-3, sensor_normal_noise_std=0.05).tactile_world(
        env, robot, seed=3)
    assert (world.point_noise_std, world.normal_noise_std) == (2e-3, 0.05)


@pytest.mark.parametrize("kwargs, name", [
    ({"width": 0.0}, "width"),
    ({"bias": float("nan")}, "bias"),
    ({"point_noise_variance": -1.0}, "point_noise_variance"),
    ({"normal_noise_variance": 0.0}, "normal_noise_variance"),
    ({"free_noise_variance": float("inf")}, "free_noise_variance"),
    ({"sensor_normal_noise_std": -0.1}, "sensor_normal_noise_std"),
    ({"free_space": 1}, "free_space"),
    ({"refit_every": -1}, "refit_every"),
    ({"refit_every": 1.5}, "refit_every"),
    ({"width_prior_std": -0.5}, "width_prior_std"),
    ({"refit_free": ("normal_noise",)}, "refit_free"),
    ({"refit_free": ()}, "refit_free"),
    ({"refit_free": ["width"]}, "refit_free"),
    ({"refit_free": ("bias", "bias")}, "refit_free"),
    ({"refit_free": ("bias",), "width_prior_std": 0.4}, "refit_free"),
])
def test_bad_values_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BeliefConfig(**kwargs)


def test_refit_fits_the_width_alone_at_a_fixed_capacity_and_never_retraces(monkeypatch):
    from gpjax_isp import hyperparameters as H
    from gpjax_isp.likelihood import log_marginal_likelihood

    cfg = BeliefConfig(width=0.03, bias=0.04, refit_every=2)
    assert [cfg.due(k) for k in range(5)] == [False, False, True, False, True]
    assert not BeliefConfig(refit_every=0).due(4)
    rng = np.random.default_rng(0)
    traces = []
    real = H.refactorised_log_marginal_likelihood  # the fitter's objective, called when it traces

    def counting(model):
        traces.append(1)
        return real(model)

    monkeypatch.setattr(H, "refactorised_log_marginal_likelihood", counting)
    traced = None
    for seed, radius in ((0, 0.04), (1, 0.06)):
        nrm = np.random.default_rng(seed).normal(size=(30, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        belief = cfg.fit(0.5 + radius * nrm[:1], nrm[:1], capacity=40)
        belief = cfg.add_contacts(belief, 0.5 + radius * nrm[1:], nrm[1:])
        belief = cfg.add_free_space(belief, rng.uniform(0.3, 0.4, (3, 3)), np.full(3, 0.05))
        refit = cfg.refit(belief)
        assert refit.capacity == 40 and int(refit.count) == 33 and refit.prior is None
        assert float(refit.bias) == 0.04 and float(refit.prior_variance) == pytest.approx(0.04**2)
        assert float(refit.width) != pytest.approx(0.03)
        assert float(log_marginal_likelihood(refit)) >= float(log_marginal_likelihood(belief))
        traced = len(traces) if traced is None else traced
    assert len(traces) == traced  # a new belief of the same capacity reuses the compiled fitter
    few = cfg.fit(POINTS[:1], NORMALS[:1], capacity=6)
    assert cfg.refit(few) is few


@pytest.mark.parametrize("free", [("prior_variance", "bias"), ("width", "prior_variance", "bias")])
def test_refit_free_estimates_the_named_hyperparameters_and_keeps_the_rest(free):
    """With a shape prior the bias is its amplitude; the noises stay the sensor's."""
    from gpjax_isp.likelihood import log_marginal_likelihood

    cfg = BeliefConfig(width=0.03, bias=0.04, refit_every=1, prior="ellipsoid", refit_free=free)
    rng = np.random.default_rng(2)  # 24 contacts on the faces of a 5 cm cube: no ellipsoid fits them exactly
    nrm = np.eye(3)[rng.integers(0, 3, 24)] * rng.choice([-1.0, 1.0], (24, 1))
    pts = 0.5 + 0.025 * np.where(nrm != 0, nrm, rng.uniform(-1, 1, (24, 3)))
    belief = cfg.add_contacts(cfg.fit(pts[:1], nrm[:1], capacity=30), pts[1:], nrm[1:])
    refit = cfg.refit(belief)
    assert refit.capacity == 30 and int(refit.count) == 24 and type(refit.prior) is type(belief.prior)
    for name, before, after in (("width", belief.width, refit.width),
                                ("prior_variance", belief.prior_variance, refit.prior_variance),
                                ("bias", belief.prior.amplitude, refit.prior.amplitude)):
        assert (float(after) != pytest.approx(float(before))) == (name in free), name
    np.testing.assert_array_equal(refit.noise, belief.noise)
    assert float(log_marginal_likelihood(refit)) >= float(log_marginal_likelihood(belief))


def test_width_prior_keeps_a_refit_of_few_contacts_near_the_configured_width():
    """width_prior_std > 0: the refit's width lies between the configured one and the
    maximum-likelihood one, and a firmer prior keeps it closer."""
    nrm = np.random.default_rng(3).normal(size=(8, 3))
    nrm[:, 2] = np.abs(nrm[:, 2]) + 0.5  # one side of the sphere, as a few grasps see it
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    widths = {}
    for std in (0.0, 1.0, 0.2):
        cfg = BeliefConfig(width=0.03, bias=0.04, refit_every=1, width_prior_std=std)
        widths[std] = float(cfg.refit(cfg.fit(0.5 + 0.05 * nrm, nrm, capacity=12)).width)
    assert abs(widths[0.0] - 0.03) > 0.005  # the likelihood alone moves the width
    lo, hi = sorted((widths[0.0], 0.03))
    assert lo < widths[1.0] < hi and lo < widths[0.2] < hi
    assert abs(widths[0.2] - 0.03) < abs(widths[1.0] - 0.03)


def test_ellipsoid_prior_follows_the_contacts_and_keeps_the_structure():
    """prior='ellipsoid': a sphere prior behind the first contact, an ellipsoid refitted
    after every update once there are 5 contacts; the pytree structure never changes (the
    grasp explorer stacks beliefs); the contacts stay on the zero level set and the
    variance is that of the constant-prior belief (the prior moves only the mean)."""
    import jax

    from gpjax_isp.priors import Ellipsoid

    rng = np.random.default_rng(0)
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = np.array([0.5, 0.0, 0.1])
    axes = np.array([0.06, 0.04, 0.03])
    pts, nrm = centre + u * axes, u / axes                      # an ellipsoid's points and normals
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    cfg, flat = BeliefConfig(prior="ellipsoid"), BeliefConfig()
    belief, plain = cfg.fit(pts[:1], nrm[:1], capacity=14), flat.fit(pts[:1], nrm[:1], capacity=14)
    assert isinstance(belief.prior, Ellipsoid) and plain.prior is None
    structure = jax.tree_util.tree_structure(belief)
    belief, plain = cfg.add_contacts(belief, pts[1:12], nrm[1:12]), flat.add_contacts(plain, pts[1:12], nrm[1:12])
    assert jax.tree_util.tree_structure(belief) == structure
    np.testing.assert_allclose(np.sort(np.asarray(belief.prior.semi_axes)), np.sort(axes), rtol=0.15)
    assert np.max(np.abs(np.asarray(belief.mean(pts[:12])))) < 3e-3   # 3 point-noise std
    inner = centre + 0.5 * u[:12] * axes                       # deep inside: solid under the shape prior
    assert np.all(np.asarray(belief.mean(inner)) < 0)
    np.testing.assert_allclose(np.asarray(belief.variance(inner)), np.asarray(plain.variance(inner)), rtol=1e-10)
    with pytest.raises(ValueError, match="prior"):
        BeliefConfig(prior="box")


def test_truth_triangles_lie_on_the_hidden_object():
    from gpjax_isp.optimisation.exploration.pictures import truth_triangles
    from gpjax_isp.robot.environment import make_environment

    env = make_environment("small", (0.6, 0.0, 0.0), 0.4)
    bounds = env.bounds(margin=0.02)
    tri = truth_triangles(env, bounds, cells=24)
    cell = float(np.max(bounds[1] - bounds[0])) / 24
    assert tri.shape[1:] == (3, 3) and len(tri) > 100
    assert np.max(np.abs(env.signed_distance(tri.reshape(-1, 3)))) < cell
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert tri.reshape(-1, 3).min(axis=0)[2] == pytest.approx(0.0, abs=cell) and area > 0
    assert truth_triangles(env, bounds + np.array([1.0, 0.0, 0.0]), cells=8).shape == (0, 3, 3)  # nothing there


def test_hull_prior_fills_the_touched_solid_and_keeps_the_structure():
    """prior='hull': the constant bias until the contacts span a hull, then the hull of the
    contacts (edge radius half the width); the pytree structure never changes, the
    contacts stay on the zero level set, and the centre of a 16 cm cube touched on its top
    and sides is inside (under the constant bias it is not: a shell)."""
    import jax

    from gpjax_isp.hull_prior import ContactHull

    rng = np.random.default_rng(2)
    a, centre = 0.16, np.array([0.6, 0.0, 0.08])
    pts, nrm = [], []
    for axis, sign in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)]:
        p = rng.uniform(-a / 2, a / 2, size=(6, 3))
        p[:, axis] = sign * a / 2
        n = np.zeros((6, 3))
        n[:, axis] = sign
        pts.append(p + centre), nrm.append(n)
    order = rng.permutation(30)
    pts, nrm = np.concatenate(pts)[order], np.concatenate(nrm)[order]
    cfg, flat = BeliefConfig(prior="hull"), BeliefConfig()
    belief, plain = cfg.fit(pts[:1], nrm[:1], capacity=32), flat.fit(pts[:1], nrm[:1], capacity=32)
    assert isinstance(belief.prior, ContactHull) and float(belief.prior.face_mask.sum()) == 0
    np.testing.assert_allclose(np.asarray(belief.mean(pts[1:5])), np.asarray(plain.mean(pts[1:5])), rtol=1e-9)
    structure = jax.tree_util.tree_structure(belief)
    belief, plain = cfg.add_contacts(belief, pts[1:], nrm[1:]), flat.add_contacts(plain, pts[1:], nrm[1:])
    assert jax.tree_util.tree_structure(belief) == structure
    np.testing.assert_allclose(float(belief.prior.edge_radius), 0.5 * cfg.width)
    assert np.max(np.abs(np.asarray(belief.mean(pts)))) < 3e-3
    assert float(belief.mean(centre)) < 0 < float(plain.mean(centre))


def test_support_prior_fills_the_space_under_a_touched_top_down_to_the_table():
    """prior='support': the hull of the contacts and their shadows on the table. A box
    touched on its top only (no 3-D hull of the contacts, so prior='hull' is the constant
    bias) is solid down to the table under the touched area, empty beside it and under
    the table; the contacts stay on the zero level set; a contact on the table casts no
    shadow; a non-finite table is refused."""
    from gpjax_isp.priors import model_hull

    rng = np.random.default_rng(3)
    top = 0.14
    pts = np.column_stack([rng.uniform(0.45, 0.55, 12), rng.uniform(-0.05, 0.05, 12), np.full(12, top)])
    nrm = np.tile([0.0, 0.0, 1.0], (12, 1))
    support = BeliefConfig(prior="support").fit(pts, nrm, capacity=16)
    hull = BeliefConfig(prior="hull").fit(pts, nrm, capacity=16)
    assert float(hull.prior.face_mask.sum()) == 0 < float(support.prior.face_mask.sum())
    assert support.prior.face_mask.shape == (BeliefConfig().hull_faces,)
    assert np.max(np.abs(np.asarray(support.mean(pts)))) < 3e-3
    inside = np.array([[0.5, 0.0, z] for z in (0.02, 0.05, 0.08)])
    assert np.all(np.asarray(support.mean(inside)) < 0) and np.all(np.asarray(hull.mean(inside)) > 0)
    beside = np.array([[0.5, 0.2, 0.05], [0.7, 0.0, 0.05], [0.5, 0.0, -0.05]])
    assert np.all(np.asarray(support.mean(beside)) > 0)
    raised = model_hull(support, amplitude=0.04, edge_radius=0.015, support_height=0.02)
    assert float(raised.mean(np.array([0.5, 0.0, 0.01]))) > 0 > float(raised.mean(np.array([0.5, 0.0, 0.05])))
    on_table = BeliefConfig(prior="support").fit(np.array([[0.5, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]), 4)
    assert float(on_table.prior.face_mask.sum()) == 0
    with pytest.raises(ValueError, match="support_height"):
        model_hull(support, amplitude=0.04, edge_radius=0.015, support_height=float("nan"))
    with pytest.raises(ValueError, match="table_top"):
        BeliefConfig(prior="support", table_top=float("inf"))
    with pytest.raises(ValueError, match="hull_faces"):
        BeliefConfig(prior="support", hull_faces=0)
    with pytest.raises(ValueError, match="faces"):
        model_hull(support, amplitude=0.04, edge_radius=0.015, faces=2.5)
    few = model_hull(support, amplitude=0.04, edge_radius=0.015, support_height=0.0, faces=6)
    assert few.face_mask.shape == (6,) and 0 < float(few.face_mask.sum()) <= 6
    assert float(few.mean(np.array([0.5, 0.2, 0.05]))) > 0
