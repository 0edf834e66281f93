"""The belief of an explorer: GPISP hyperparameters, observation noise and the simulated
sensor, shared by the grasp-sequence (Algorithm 2) and fingertip (Algorithm 3) explorers.

Observations enter the GPISP (:class:`gpjax_isp.GPISP`) with noise *variances*: a
contact is a surface point (value 0) with an outward normal; a free-space observation is
a value m = r at a point the robot passed without touching (no normal). The simulated
sensor (:class:`gpjax_isp.robot.tactile_world.TactileWorld`) perturbs contacts with
*standard deviations* (metres for points, radians for normals).

Notation: N observations, C the belief's capacity (observations it can hold).

**Width by marginal likelihood (opt-in).** With ``refit_every = k > 0`` the configured
width is only the start: every k updates (grasps, or tip contacts) :meth:`BeliefConfig.refit`
re-estimates it by maximising the log marginal likelihood of everything the belief holds
(:func:`gpjax_isp.hyperparameters.fit_hyperparameters`, warm-started from the current
width, restarts spread over [L/10, L]), at the belief's fixed capacity, so the fitter
compiles once per capacity and the planner and controller, whose inputs keep their
shapes and pytree structure, never retrace. The prior mean (constant bias) and prior
variance stay as configured: the aware controller's variance target is the prior
variance and the fingertip controller's far threshold is tied to the bias. The
ellipsoid prior of ``GPISP.fit``'s default is not used here: a belief that switched
prior type would change pytree structure, and the grasp explorer stacks the beliefs of
its sequences into one batched plan.

Why it is off by default: on the default ``gpisp explore`` run (small object, seed 0,
one contact a grasp) refitting every 3 grasps moved the width from 3 to 7.1 cm at the
first refit with 7 observations, and eps rose from 0.57 to 3.58 (0.76 after 10 grasps,
against 0.57 at grasp 5 with the fixed width): a handful of contacts on one side of an
object makes a wide kernel likely, and the likelihood sees nothing of the space the
wide kernel then fills. A width prior (``width_prior_std``) holds the first refits near
the configured width, but it did not make refits pay either: in a 120-pair CPU pilot on
fresh seeds (``benchmarks/results/explore_width_prior_pilot_cpu``, refits every 3
grasps, s = 0.4) the fitted widths settled at 3.3-5.4 cm, Chamfer and F-score improved
on the thesis kinds (-9 mm, +0.09) but eps did not, and on the held-out kinds eps got
worse (+0.13, p 4e-4): the wider kernel fills cavities and grows volume beside thin parts.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from gpjax_isp.hyperparameters import NAMES, FitConfig, FitStatus, fit_hyperparameters
from gpjax_isp.model import GPISP, ML_MIN_POINTS
from gpjax_isp.priors import contact_prior, contact_weights, model_hull
from gpjax_isp.robot.model import Robot
from gpjax_isp.robot.environment import Environment
from gpjax_isp.robot.tactile_world import TactileWorld
from gpjax_isp.optimisation.checks import check_number

__all__ = ["BeliefConfig", "PRIORS", "REFIT_NAMES", "WIDTH_FIT"]

PRIORS = ("constant", "ellipsoid", "hull", "support")

REFIT_NAMES = ("width", "prior_variance", "bias")  # what a belief's refit may estimate (BeliefConfig.refit_free)
HULL_EDGE_FRACTION = 0.5  # the hull prior's edge radius, a fraction of the width (0.1: belief_priors/sharp_hull)

WIDTH_FIT = FitConfig(fixed=("prior_variance", "bias", "point_noise", "normal_noise"), follow_width=())


@dataclasses.dataclass(frozen=True)
class BeliefConfig:
    """GP belief and sensor-noise settings of an explorer (hashable).

    Each explorer gives its own default (``ExploreConfig.belief``,
    ``FingertipConfig.belief``); the defaults here are the grasp explorer's.

    Attributes:
        width: w, covariance width of the GPISP (m).
        bias: prior mean far from data (m); the prior variance is bias^2.
        point_noise_variance: value noise variance of a contact point (m^2).
        normal_noise_variance: noise variance of a contact normal's components. Besides
            the sensor it must absorb what the smooth kernel cannot follow: at 0.01, two
            contacts on either side of an edge make the mean overshoot and bulge beyond it
            (a bottle's neck grew a phantom of its whole volume); 0.05 rounds the edge
            instead and lowers eps on visible-surface contacts of every edged kind
            (``benchmarks/results/belief_priors/normal_noise_0.05``). The grasp
            explorer's belief (``ExploreConfig.belief``) takes 0.05: on 200 fresh pairs it
            lowered the aware eps at grasp 20 (paired median -0.023, p 0.005;
            ``benchmarks/results/explore_normal_noise_h200``). The class default stays 0.01:
            0.05 did not raise the grasp benchmark's holds on its tuning seeds, and it
            blurred the valve's tubes (the fingertip explorer).
        free_space: add free-space value observations after a motion that touched
            nothing (an extension of the thesis's algorithms).
        free_noise_variance: value noise variance of a free-space observation (m^2).
        sensor_point_noise_std: simulated contact position noise, standard deviation (m).
        sensor_normal_noise_std: simulated normal noise, angular standard deviation per
            tangent direction (rad).
        refit_every: re-estimate the width by marginal likelihood every this many
            updates (module docstring); 0 (default) keeps ``width`` fixed, the thesis'
            setting.
        refit_free: the hyperparameters each refit estimates, among :data:`REFIT_NAMES`:
            the width (default), the prior variance sp2 and the bias (with a shape prior
            its amplitude); the others keep their values. The noises are never refitted:
            they are the sensor's, not the belief's.
        width_prior_std: s of a log-normal prior on the refitted width around ``width``
            (``log w ~ N(log width, s^2)``, :attr:`gpjax_isp.hyperparameters.FitConfig.width_prior`):
            the refit is then a posterior mode, held near the hand's detail size while
            the contacts are few; 0 (default): maximum likelihood.
        prior: the prior mean: 'constant' (the bias, the thesis') or 'ellipsoid': a
            shape prior fitted in closed form to the contacts after every update
            (:func:`gpjax_isp.priors.contact_prior`; a sphere behind the contacts until
            there are ``ML_MIN_POINTS`` of them), so the belief of a solid stays solid
            between the touches (module docstring of :mod:`gpjax_isp.priors`). Not the
            default: in a 16-pair CPU pilot (``benchmarks/results/explore_prior_pilot_cpu``)
            the naive controller's mean eps after 10 grasps was 1.97 with it against 0.75
            with the constant bias; an ellipsoid fitted to a few one-sided contacts grows
            phantom volume (cup 10.8, torus 4.2). Or 'hull': the convex hull of the
            contacts (:func:`gpjax_isp.priors.model_hull`, recomputed after every
            update, amplitude the bias, edge radius half the width): negative only
            inside the hull, which lies inside a convex object, so it fills a touched
            solid without growing beyond the contacts; the constant bias until the
            contacts span a hull. At this edge radius the smoothing leaves a hull
            thinner than a few centimetres, or one of many faces, without negative
            prior (:mod:`gpjax_isp.hull_prior`); a sharper one (a tenth of the width)
            was worse on visible-surface contacts on 7 of 8 kinds
            (``benchmarks/results/belief_priors/sharp_hull``). Not the default either:
            on visible-surface contacts (``benchmarks/results/belief_priors``) it lowers eps of the big box (0.70
            -> 0.40 at 24 contacts, held-out seeds, belief above the table) and leaves the other kinds within
            0.03, but in an 8-pair x 10-grasp pilot of the explorer
            (``benchmarks/results/explore_prior_pilot_cpu``) the grasps' few, clustered
            contacts span thin hulls and eps did not change (paired p 0.84 naive).
            Or 'support': the hull of the contacts and of their shadows on the table
            (:func:`gpjax_isp.priors.model_hull` with ``support_height=table_top``):
            an object rests on the table, so the space between a touched top and the
            table is taken as filled until contacts say otherwise. The grasp
            explorer's default (``ExploreConfig.belief``) since 2026-12-25, once a grasp
            that taught nothing was no longer repeated: on 100 fresh pairs it lowered
            eps on the thesis kinds (aware at grasp 20 0.464 -> 0.337, p 3e-6) and left
            the held-out ones as they were (``benchmarks/results/explore_support_h200``).
            Earlier pilots, with repeated grasps (``explore_support_pilot_cpu``,
            ``explore_support_via_pilot_h200``), had found no significant change. Not
            the class default: the grasp benchmark's beliefs of 60 contacts held fewer
            grasps with it (``benchmarks/results/grasp_heldout_belief_variants/support``)
            and the fingertip explorer's valve has holes. With the 64-face budget a
            plan takes about 1.1-1.5x that of the constant prior.
        table_top: height of the table the object stands on (m, world z; the robot's
            world has it at 0), for the 'support' prior.
        hull_faces: face capacity of the 'hull' and 'support' priors
            (:func:`gpjax_isp.priors.model_hull` ``faces``): every potential query of the
            planner evaluates all of them. A hull with more faces is built from fewer
            contacts, in farthest-point order (a hull inside the full one). 64 holds the
            support hull of 20 contacts (25 faces) with room.
    """
    width: float = 0.03
    bias: float = 0.04
    point_noise_variance: float = 1e-6
    normal_noise_variance: float = 0.01
    free_space: bool = True
    free_noise_variance: float = 2.5e-5
    sensor_point_noise_std: float = 0.0
    sensor_normal_noise_std: float = 0.0
    refit_every: int = 0
    refit_free: tuple[str, ...] = ("width",)
    prior: str = "constant"
    width_prior_std: float = 0.0
    table_top: float = 0.0
    hull_faces: int = 64

    def __post_init__(self):
        for name in ("width", "bias", "point_noise_variance", "normal_noise_variance",
                     "free_noise_variance"):
            check_number(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("sensor_point_noise_std", "sensor_normal_noise_std"):
            check_number(name, getattr(self, name), low=0.0)
        if not isinstance(self.free_space, bool):
            raise ValueError(f"free_space must be a bool, got {self.free_space!r}")
        check_number("refit_every", self.refit_every, low=0, integer=True)
        check_number("width_prior_std", self.width_prior_std, low=0.0)
        if (not isinstance(self.refit_free, tuple) or not self.refit_free
                or any(n not in REFIT_NAMES for n in self.refit_free) or len(set(self.refit_free)) < len(self.refit_free)):
            raise ValueError(f"refit_free must be a non-empty tuple of distinct names among {REFIT_NAMES}, "
                             f"got {self.refit_free!r}")
        if self.width_prior_std > 0 and "width" not in self.refit_free:
            raise ValueError("width_prior_std needs 'width' in refit_free")
        check_number("table_top", self.table_top)
        check_number("hull_faces", self.hull_faces, low=1, integer=True)
        if self.prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {self.prior!r}")

    def due(self, updates: int) -> bool:
        """Whether the width is re-estimated after update number ``updates`` (1, 2, ...)."""
        return self.refit_every > 0 and updates > 0 and updates % self.refit_every == 0

    def refit(self, belief: GPISP) -> GPISP:
        """The belief with its width re-estimated (module docstring): same observations,
        capacity, prior mean and prior variance. Unchanged below
        :data:`gpjax_isp.model.ML_MIN_POINTS` observations, or when the fit is not finite."""
        if int(belief.count) < ML_MIN_POINTS:
            return belief
        config = self.fit_config()
        fitted, report = fit_hyperparameters(belief, config)
        return belief if int(report.status) == FitStatus.NON_FINITE else fitted

    def fit_config(self) -> FitConfig:
        """The :class:`~gpjax_isp.hyperparameters.FitConfig` of :meth:`refit`: the names not
        in ``refit_free`` fixed, nothing scaled with the width, restarts only over a free
        width, and the width prior of ``width_prior_std``."""
        fixed = tuple(n for n in NAMES if n not in self.refit_free)
        config = dataclasses.replace(WIDTH_FIT, fixed=fixed, restarts=WIDTH_FIT.restarts if "width" in self.refit_free else 1)
        if self.width_prior_std > 0:
            config = dataclasses.replace(config, width_prior=(float(self.width), float(self.width_prior_std)))
        return config

    def fit(self, points, normals, capacity: int) -> GPISP:
        """The belief from contacts: points (N, 3), outward normals (N, 3), room for C,
        with the configured width (the start of later refits) and prior mean."""
        belief = GPISP.fit(points, normals, width=self.width, bias=self.bias,
                           point_noise=self.point_noise_variance,
                           normal_noise=self.normal_noise_variance, capacity=capacity)
        return self.update_prior(belief)

    def update_prior(self, belief: GPISP) -> GPISP:
        """The belief with its shape prior refitted to its contacts ('ellipsoid'; the same
        factor, only the weights are solved again: :meth:`GPISP.with_prior_mean`), or
        unchanged ('constant')."""
        if self.prior == "constant":
            return belief
        if self.prior in ("hull", "support"):
            support = self.table_top if self.prior == "support" else None
            return _with_prior(belief, model_hull(belief, amplitude=self.bias, support_height=support,
                                                  faces=self.hull_faces,
                                                  edge_radius=HULL_EDGE_FRACTION * self.width))
        contacts = int(jnp.sum(contact_weights(belief)))
        return _with_contact_prior(belief, "ellipsoid" if contacts >= ML_MIN_POINTS else "sphere")

    def add_contacts(self, belief: GPISP, points, normals) -> GPISP:
        """The belief with contacts (N, 3) points and (N, 3) outward normals added (and its
        shape prior refitted, :meth:`update_prior`)."""
        return self.update_prior(belief.add(points, normals, point_noise=self.point_noise_variance,
                                            normal_noise=self.normal_noise_variance))

    def add_free_space(self, belief: GPISP, points, values) -> GPISP:
        """The belief with free-space values m(points (N, 3)) = values (N,) added."""
        return belief.add(points, None, values=values, point_noise=self.free_noise_variance)

    def tactile_world(self, env: Environment, robot: Robot, seed: int) -> TactileWorld:
        """The simulated sensor on ``env`` with this config's noise, seeded."""
        return TactileWorld(env, robot=robot, point_noise_std=self.sensor_point_noise_std,
                            normal_noise_std=self.sensor_normal_noise_std, seed=seed)


@jax.jit
def _with_prior(belief: GPISP, prior) -> GPISP:
    return belief.with_prior_mean(prior)


@functools.partial(jax.jit, static_argnames="kind")
def _with_contact_prior(belief: GPISP, kind: str) -> GPISP:
    return belief.with_prior_mean(contact_prior(belief, kind))
