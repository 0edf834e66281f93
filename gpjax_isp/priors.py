"""Prior means fitted to the contacts, so that solid objects stay solid.

Notation: d dimension, C capacity (points), N contacts (points with observed
normals), x_i points (N, d), n_i outward unit normals (N, d), L the data's extent.

**Why.** With a constant positive bias, the posterior mean returns to the bias
wherever no observation is within a few widths: deep inside a large solid the mean
rises above zero again and the belief is a shell (a traced square comes out as a
ring). A prior mean that is negative inside the contacts keeps the interior solid;
the GP then only corrects the prior's shape near the data.

**The prior.** :class:`Ellipsoid`, the shape potential ``A phi(d)`` of
:mod:`gpjax_isp.shapes` with the radial distance
``d(x) = s rho (|E^-1 (x - c)| - 1)``, ``E = R diag(a)``, ``rho = min(a)`` and the
default scale ``s = 1 / rho``, so ``d = q - 1`` with ``q = |E^-1 (x - c)|``: zero on
the ellipsoid, ``-1`` at the centre (phi's minimum, so no spurious zero inside),
growing without bound outside, exactly the sphere's ``d`` when all a are equal.

**Fitted in closed form from points and normals** (:func:`fit_sphere`,
:func:`fit_ellipsoid`):

* sphere: each contact says the centre lies a radius r behind it along its normal,
  ``c = x_i - r n_i``; least squares over (c, r) gives
  ``r = sum (x_i - xbar).(n_i - nbar) / sum |n_i - nbar|^2`` and ``c = xbar - r nbar``.
  For points sampled uniformly on a closed surface nbar -> 0 and
  ``r -> d V / A`` (divergence theorem: the volume-to-area radius), exact for a
  sphere, the inscribed radius of a cube or square;
* ellipsoid: with that centre, the support values ``h_i = (x_i - c).n_i`` of an
  ellipsoid obey ``h_i^2 = n_i^T S n_i``, ``S = E E^T``, which is linear in S; least
  squares with a small ridge towards the sphere's ``r^2 I`` (so directions the
  normals never see keep the sphere's radius), contacts with ``h_i <= 0`` (concave
  parts) left out. A box's face normals give its inscribed ellipsoid.

Semi-axes are clipped to ``[L / 20, 2 L]``: a prior thinner than a twentieth of the
data is not a solid the contacts could support, one larger than twice the data
is flat over it. Degenerate inputs (all normals alike, fewer than two contacts) fall
back to a sphere of radius L / 2 behind the mean contact.

**The hull** (``"hull"``, :mod:`gpjax_isp.hull_prior`): the convex hull of the
contacts, negative only inside it, so on a convex object it never reaches beyond the
object; where an ellipsoid cannot follow the contacts (a box touched along paths on
its faces) it keeps the solid solid. Computed on the host.

**Choosing the prior** (:func:`fit_prior`): each candidate (``"constant"``: today's
bias; ``"sphere"``; ``"ellipsoid"``; ``"hull"``; default :data:`DEFAULT_CANDIDATES`,
the constant and the ellipsoid; :data:`CHOICE_CANDIDATES` adds the hull) gets its
hyperparameters fitted by :func:`gpjax_isp.hyperparameters.fit_hyperparameters`
(the constant bias: the width; a shape prior: width, sp2 and amplitude, starting
from :func:`candidate_start`), and the candidate of highest log marginal likelihood
is returned. The shape prior's geometry comes from the same data and it has two more
fitted hyperparameters, so the comparison favours it (an empirical-Bayes choice, no
penalty for the extra parameters). Where the object departs from the ellipsoid the
contacts override the prior near them: on an annulus traced inside and out
(36 + 16 contacts) the ellipsoid is chosen and the hole stays open (mean +15 mm at
its centre, -7 mm in the ring).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gpjax_isp import validation as V
from gpjax_isp.distances import radial
from gpjax_isp.hull_prior import ContactHull, contact_hull, hull_subset
from gpjax_isp.hyperparameters import FitConfig, FitReport, data_extent, fit_hyperparameters
from gpjax_isp.model import ML_MIN_POINTS, GPISP
from gpjax_isp.shapes import ShapePotential

__all__ = [
    "Ellipsoid",
    "CANDIDATES",
    "SEMI_AXIS_RANGE",
    "PriorChoice",
    "contact_weights",
    "weighted_mean",
    "fit_sphere",
    "fit_ellipsoid",
    "contact_prior",
    "model_hull",
    "slope_amplitude",
    "residual_prior_variance",
    "candidate_start",
    "check_candidates",
    "fit_candidates",
    "candidate_log_likelihoods",
    "fit_prior",
    "fit_default",
]

CANDIDATES = ("constant", "sphere", "ellipsoid", "hull")
DEFAULT_CANDIDATES = ("constant", "ellipsoid")  # traceable: fit_candidates under jit and vmap
# the default choice with the hull (host only). Not GPISP.fit's default: in the
# hyperparameters benchmark it raised the mean similarity of 80 rows by 0.05 (9 better, 4
# worse), but it costs a third fit and a third fitter compile per capacity (a process's
# first fit of 40 3-D contacts 7 -> 15 s on two CPU cores)
CHOICE_CANDIDATES = ("constant", "ellipsoid", "hull")
HULL_FACES_PER_POINT = 2  # a 3-D hull of N points has at most 2N - 4 faces
SEMI_AXIS_RANGE = (1.0 / 20.0, 2.0)  # fractions of the extent L
RIDGE = 1e-3  # ellipsoid least squares: weight of the pull towards the sphere


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class Ellipsoid(ShapePotential):
    """Ellipsoid (an ellipse in 2-D) with the radial distance of the module docstring.

    ``d(x) = s rho (q - 1)``, ``q = |u|``, ``u = B (x - c)``, ``B = diag(1/a) R^T``;
    ``grad d = s rho B^T n`` and ``Hess d = s rho B^T (I - n n^T) B / q`` with
    ``n = u / q``. Undefined at the centre (finite there, as for the sphere).

    Attributes:
        center: Centre ``c``, shape ``(dim,)``.
        semi_axes: Semi-axes ``a``, shape ``(dim,)``.
        rotation: Orthonormal ``R`` whose columns are the axes, ``(dim, dim)``.
        scale: Distance scale ``s``, shape ``()`` (default ``1 / min(a)``).
        amplitude: Potential amplitude ``A``, shape ``()``.
    """

    center: jax.Array
    semi_axes: jax.Array
    rotation: jax.Array
    scale: jax.Array
    amplitude: jax.Array

    @classmethod
    def create(cls, center, semi_axes, rotation=None, scale=None, amplitude=1.0, dtype=None) -> "Ellipsoid":
        """Validated constructor (arguments as the attributes; ``rotation`` default
        identity, checked orthonormal to 1e-6). Raises ValueError naming the argument."""
        dt = V.shape_dtype((center, semi_axes, rotation, scale, amplitude), dtype)
        c = V.check_center(center, dt)
        dim = c.shape[0]
        a = V.check_array("semi_axes", semi_axes, dt, shape=(dim,), positive=True)
        rot = jnp.eye(dim, dtype=dt) if rotation is None else V.check_array("rotation", rotation, dt,
                                                                             shape=(dim, dim))
        if not V.is_traced(rot):
            err = float(np.max(np.abs(np.asarray(rot).T @ np.asarray(rot) - np.eye(dim))))
            if not err <= 1e-6:
                raise ValueError(f"rotation must be orthonormal (|R^T R - I| = {err:.3g})")
        return cls(c, a, rot, V.check_scale(scale, 1.0 / jnp.min(a), dt), V.check_amplitude(amplitude, dt))

    def _unit_coordinates(self, x):
        b = self.rotation.T / self.semi_axes[:, None]
        return b, b @ (x - self.center)

    def _distance_point(self, x):
        _, u = self._unit_coordinates(x)
        q, _, _ = radial(u, jnp.eye(self.dim, dtype=u.dtype))
        return self.scale * jnp.min(self.semi_axes) * (q - 1.0)

    def _distance_derivatives_point(self, x):
        b, u = self._unit_coordinates(x)
        q, n, h = radial(u, jnp.eye(self.dim, dtype=u.dtype))
        s = self.scale * jnp.min(self.semi_axes)
        return s * (q - 1.0), s * (b.T @ n), s * (b.T @ h @ b)


def contact_weights(model: GPISP) -> jax.Array:
    """(C,) 1.0 for held points whose normal is observed (contacts), else 0.0."""
    return jnp.all(model.mask[:, 1:], axis=1).astype(model.dtype) * model.mask[:, 0]


def weighted_mean(weights, x):
    """(d,) sum_i w_i x_i / max(sum_i w_i, 1) of x (C, d) with weights (C,): 0 for no weight."""
    return jnp.sum(weights[:, None] * x, axis=0) / jnp.maximum(jnp.sum(weights), 1.0)


def fit_sphere(points, normals, weights, extent):
    """Centre (d,) and radius () from contacts by least squares on c = x_i - r n_i.

    Args:
      points, normals: (C, d) contacts (normals of unit length).
      weights: (C,) 1 for contacts to use, 0 to ignore.
      extent: () L, for the fallback and the clip to ``SEMI_AXIS_RANGE``.
    """
    xbar, nbar = weighted_mean(weights, points), weighted_mean(weights, normals)
    dn = normals - nbar
    spread = jnp.sum(weights * jnp.sum(dn * dn, axis=1))
    along = jnp.sum(weights * jnp.sum((points - xbar) * dn, axis=1))
    count = jnp.sum(weights)
    usable = (count >= 2) & (spread > 1e-6 * jnp.maximum(count, 1.0)) & (along > 0)
    radius = jnp.where(usable, along / jnp.where(usable, spread, 1.0), 0.5 * extent)
    radius = jnp.clip(radius, SEMI_AXIS_RANGE[0] * extent, SEMI_AXIS_RANGE[1] * extent)
    return xbar - radius * nbar, radius


def _quadratic_features(normals):
    """(C, m) features f with f . vech(S) = n^T S n, m = d (d + 1) / 2."""
    d = normals.shape[1]
    rows, cols = np.triu_indices(d)
    factor = jnp.asarray(np.where(rows == cols, 1.0, 2.0), normals.dtype)  # keeps float32 models float32
    return normals[:, rows] * normals[:, cols] * factor, rows, cols


def fit_ellipsoid(points, normals, weights, extent):
    """Centre (d,), semi-axes (d,) and rotation (d, d) from contacts (module docstring).

    Args as :func:`fit_sphere`. The semi-axes are sorted ascending, the rotation's
    columns are the matching axes.
    """
    centre, radius = fit_sphere(points, normals, weights, extent)
    d = points.shape[1]
    support = jnp.sum((points - centre) * normals, axis=1)
    w = weights * (support > 0)
    feats, rows, cols = _quadratic_features(normals)
    sphere = jnp.where(rows == cols, radius**2, 0.0)
    gram = feats.T @ (w[:, None] * feats)
    ridge = RIDGE * (jnp.trace(gram) / feats.shape[1] + 1.0)
    rhs = feats.T @ (w * support**2) + ridge * sphere
    vech = jnp.linalg.solve(gram + ridge * jnp.eye(feats.shape[1], dtype=gram.dtype), rhs)
    s = jnp.zeros((d, d), points.dtype).at[rows, cols].set(vech)
    s = s + jnp.triu(s, 1).T
    eig, rotation = jnp.linalg.eigh(s)
    lo, hi = SEMI_AXIS_RANGE[0] * extent, SEMI_AXIS_RANGE[1] * extent
    semi_axes = jnp.sqrt(jnp.clip(eig, lo**2, hi**2))
    return centre, semi_axes, rotation


def slope_amplitude(prior, model: GPISP) -> jax.Array:
    """A () matching the prior's slope to the normals: argmin_A sum |n_i - A grad phi_i|^2
    over the contacts, with phi the prior at unit amplitude, clipped to [L/50, 2 L]."""
    weights = contact_weights(model)
    unit = dataclasses.replace(prior, amplitude=jnp.ones((), model.dtype))
    slope = unit.gradient(model.points)
    along = jnp.sum(weights * jnp.sum(slope * model.targets[:, 1:], axis=1))
    square = jnp.sum(weights * jnp.sum(slope * slope, axis=1))
    extent = data_extent(model)
    amplitude = jnp.where(square > 0, along / jnp.where(square > 0, square, 1.0), extent / 3.0)
    return jnp.clip(amplitude, extent / 50.0, 2.0 * extent)


def residual_prior_variance(model: GPISP) -> jax.Array:
    """A moment estimate of sp2 () from the residuals y - m0: value rows have prior
    variance sp2 and gradient rows sp2 / w^2, so sp2 ~ mean(r_v^2 and w^2 r_g^2) over the
    observed rows; clipped to [(L/20)^2, (5 L)^2] (the fitter's default bounds)."""
    r = model.residuals().reshape(model.mask.shape)
    scale = jnp.concatenate([jnp.ones((1,), model.dtype), jnp.full((model.dim,), model.width**2)])
    squares = jnp.where(model.mask, r * r * scale, 0.0)
    estimate = jnp.sum(squares) / jnp.maximum(jnp.sum(model.mask), 1)
    extent = data_extent(model)
    return jnp.clip(estimate, (extent / 20.0) ** 2, (5.0 * extent) ** 2)


def contact_prior(model: GPISP, kind: str = "ellipsoid", amplitude=None) -> Ellipsoid:
    """The sphere or ellipsoid prior fitted to the model's contacts; jit-able.

    Args:
      model: a GPISP; only points with observed normals are used.
      kind: ``"sphere"`` or ``"ellipsoid"``.
      amplitude: () the prior's far value A; None: :func:`slope_amplitude`.
    """
    if kind not in ("sphere", "ellipsoid"):
        raise ValueError(f"kind must be 'sphere' or 'ellipsoid', got {kind!r}")
    weights = contact_weights(model)
    normals = model.targets[:, 1:]
    extent = data_extent(model)
    dtype = model.dtype
    if kind == "sphere":
        centre, radius = fit_sphere(model.points, normals, weights, extent)
        semi_axes, rotation = jnp.full((model.dim,), radius, dtype), jnp.eye(model.dim, dtype=dtype)
    else:
        centre, semi_axes, rotation = fit_ellipsoid(model.points, normals, weights, extent)
    prior = Ellipsoid(centre, semi_axes, rotation, 1.0 / jnp.min(semi_axes), jnp.ones((), dtype))
    amp = slope_amplitude(prior, model) if amplitude is None else jnp.asarray(amplitude, dtype)
    return dataclasses.replace(prior, amplitude=amp)


def model_hull(model: GPISP, *, amplitude, edge_radius, support_height=None, faces=None) -> ContactHull:
    """The :class:`~gpjax_isp.hull_prior.ContactHull` of the model's contacts (host, not
    traced), so every model of a capacity gets a prior of one shape.

    With ``support_height`` h (m, the supporting table's top in the model's last
    coordinate) the hull also holds each contact's shadow on the table (the point with
    its last coordinate set to h): the *support hull*, the hull of the contacts extruded
    down to the table they rest on, as tabletop perception completes a partial view. A
    contact at or below h casts no shadow.

    Args:
        model: a concrete GPISP.
        amplitude, edge_radius: as :func:`~gpjax_isp.hull_prior.contact_hull`.
        support_height: h (m), or None for the hull of the contacts alone.
        faces: P, the prior's face capacity. Every potential query evaluates all P
            faces, so a P near the hull's real face count keeps the prior cheap. None:
            room for any hull of the model's capacity C (:data:`HULL_FACES_PER_POINT`
            C faces, twice that with shadows). A hull with more than P faces is built
            from the most points, in farthest-point order, whose hull fits
            (:func:`~gpjax_isp.hull_prior.hull_subset`): a hull inside the full one.

    Raises:
        ValueError: for a traced model, a non-finite ``support_height`` or a ``faces``
            that is not a positive int.
    """
    if V.is_traced(model.points):
        raise ValueError("model must be concrete (not traced) for the hull prior: it is computed on the host")
    if faces is not None and (isinstance(faces, bool) or not isinstance(faces, (int, np.integer)) or faces < 1):
        raise ValueError(f"faces must be a positive int or None, got {faces!r}")
    held = np.asarray(contact_weights(model)) > 0
    points = np.asarray(model.points)[held]
    capacity = HULL_FACES_PER_POINT * model.capacity
    if support_height is not None:
        h = float(support_height)
        if not np.isfinite(h):
            raise ValueError(f"support_height must be a finite number, got {support_height!r}")
        shadows = points[points[:, -1] > h].copy()
        shadows[:, -1] = h
        points, capacity = np.concatenate([points, shadows]), 2 * capacity
    if faces is not None:
        points, capacity = hull_subset(points, int(faces)), int(faces)
    return contact_hull(points, capacity, amplitude=float(amplitude), edge_radius=float(edge_radius),
                        dtype=model.dtype)


@partial(jax.jit, static_argnames=("name",))  # one program: eagerly, the prior fit's many small operations compile one by one
def candidate_start(model: GPISP, name: str, width=None, hull=None) -> GPISP:
    """The model with candidate ``name``'s prior and starting hyperparameters: the
    constant bias as held by the model; a shape prior with its slope amplitude and sp2
    from :func:`residual_prior_variance` (so its fit starts near the optimum). ``width``
    None keeps the model's; ``hull`` is the "hull" candidate's prior (:func:`model_hull`)."""
    if name == "constant":
        return model.with_hyperparameters(prior=None, width=width)
    prior = (dataclasses.replace(hull, amplitude=slope_amplitude(hull, model)) if name == "hull"
             else contact_prior(model, name))
    start = model.with_hyperparameters(prior=prior, width=width)
    return start.with_hyperparameters(prior_variance=residual_prior_variance(start),
                                      bias=start.prior.amplitude)


class PriorChoice(NamedTuple):
    """Outcome of :func:`fit_prior`.

    Attributes:
      name: the chosen candidate (host str).
      candidates: the candidates tried, in order.
      log_likelihoods: (K,) host floats, the fitted log marginal likelihood of each.
      reports: one :class:`~gpjax_isp.hyperparameters.FitReport` per candidate.
    """

    name: str
    candidates: tuple[str, ...]
    log_likelihoods: np.ndarray
    reports: tuple[FitReport, ...]


def check_candidates(candidates) -> None:
    """ValueError unless ``candidates`` is a non-empty tuple among :data:`CANDIDATES`."""
    if not isinstance(candidates, tuple) or not candidates or any(c not in CANDIDATES for c in candidates):
        raise ValueError(f"candidates must be a non-empty tuple among {CANDIDATES}, got {candidates!r}")


def fit_candidates(model: GPISP, config: FitConfig = FitConfig(),
                   candidates: tuple[str, ...] = DEFAULT_CANDIDATES) -> tuple[tuple[GPISP, FitReport], ...]:
    """Each candidate prior's fitted model and report, in order; jit- and vmap-able
    without ``"hull"`` (whose hull is computed on the host, :func:`model_hull`).

    Each fit starts from :func:`candidate_start`, the second and later ones from the
    first's fitted width; the hull's edge radius is half that width. :func:`fit_prior`
    keeps the one of highest ``report.log_likelihood``; a batched caller (a stack of
    models under ``jax.vmap``) picks per element the same way.
    """
    check_candidates(candidates)
    fits, width = [], None
    for name in candidates:
        hull = None
        if name == "hull":
            start_width = model.width if width is None else width
            hull = model_hull(model, amplitude=model.bias, edge_radius=0.5 * start_width)
        fits.append(fit_hyperparameters(candidate_start(model, name, width, hull), config))
        width = fits[0][1].hyperparameters.width
    return tuple(fits)


def candidate_log_likelihoods(fits) -> jax.Array:
    """(K,) fitted log marginal likelihood of each of :func:`fit_candidates`' fits, -inf
    where it is not finite: the argmax is the chosen candidate (jit- and vmap-able)."""
    values = jnp.stack([report.log_likelihood for _, report in fits])
    return jnp.where(jnp.isfinite(values), values, -jnp.inf)


def fit_prior(model: GPISP, config: FitConfig = FitConfig(),
              candidates: tuple[str, ...] = DEFAULT_CANDIDATES) -> tuple[GPISP, PriorChoice]:
    """Fits each candidate prior's hyperparameters and keeps the most likely one.

    Runs on the host (the candidates differ in pytree structure); each candidate's fit
    is compiled once per capacity and dimension. Cost: one
    :func:`~gpjax_isp.hyperparameters.fit_hyperparameters` per candidate
    (:func:`fit_candidates`).

    Args:
      model: a GPISP holding contacts (its prior is replaced; its hyperparameters start
        every candidate's fit).
      config: the fitter's settings, shared by all candidates.
      candidates: a non-empty subset of :data:`CANDIDATES`.

    Returns:
      (the fitted model of the chosen candidate, a :class:`PriorChoice`). A candidate
      whose fit is not finite is never chosen; if none is, the constant one is returned.
    """
    check_candidates(candidates)
    if not isinstance(model, GPISP):
        raise TypeError(f"model must be a GPISP, got {type(model).__name__}")
    fits = fit_candidates(model, config, candidates)
    values = np.asarray(candidate_log_likelihoods(fits))
    best = int(np.argmax(values))
    return fits[best][0], PriorChoice(candidates[best], candidates, values, tuple(r for _, r in fits))


def fit_default(model: GPISP, config: FitConfig = FitConfig(),
                candidates: tuple[str, ...] = DEFAULT_CANDIDATES) -> tuple[GPISP, PriorChoice | None]:
    """What ``GPISP.fit(..., hyperparameters="ml")`` runs on its extent-rule model
    (``candidates=CHOICE_CANDIDATES`` adds the hull to the choice).

    * fewer than :data:`gpjax_isp.model.ML_MIN_POINTS` observation points: the model
      unchanged and None (the rule stays);
    * the constant bias (``model.prior`` None): :func:`fit_prior` over ``candidates``;
    * a prior given by the user: its hyperparameters fitted by
      :func:`~gpjax_isp.hyperparameters.fit_hyperparameters` (its amplitude held when it
      has none), reported as the one candidate ``"given"``.

    Warm start: the model's own hyperparameters start the fit, so calling this again
    on a fitted model extended by ``add`` refines its values (exploration does so every
    few grasps). Host function (it reads the count and the choice); compiled once per
    capacity, dimension and prior type.
    """
    if not isinstance(model, GPISP):
        raise TypeError(f"model must be a GPISP, got {type(model).__name__}")
    if int(model.count) < ML_MIN_POINTS:
        return model, None
    if model.prior is None:
        return fit_prior(model, config, candidates)
    if not hasattr(model.prior, "amplitude") and "bias" not in config.fixed:
        config = dataclasses.replace(config, fixed=config.fixed + ("bias",))
    fitted, report = fit_hyperparameters(model, config)
    value = float(report.log_likelihood)
    return fitted, PriorChoice("given", ("given",), np.array([value if np.isfinite(value) else -np.inf]),
                               (report,))
