"""Potentials shared by the geometry, io and plot tests: a GPISP of a 5 cm sphere (all
over, or without its bottom cap), a 2-D circle, and plain signed-distance blobs.

The builders are cached, so every test file of one pytest run shares the same models and
meshes (and, through equal shapes, the same compiled code)."""

import functools

import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from gpjax_isp import GPISP
from gpjax_isp.geometry.meshing import marching_cubes
from gpjax_isp.geometry.narrow_band import narrow_band

R = 0.05
BOX = np.array([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]])


def fibonacci_sphere(n, radius=R, centre=(0.0, 0.0, 0.0)):
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azim = np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], 1)
    return np.asarray(centre) + radius * unit, unit


class SignedDistanceBlobs:
    """Union of spheres as a signed distance: a plain object (not a pytree), no variance."""

    def __init__(self, centres, radius):
        self.centres = np.asarray(centres, float)
        self.radius = radius
        self.dim = 3

    def _parts(self, x):
        r = x[:, None, :] - jnp.asarray(self.centres)[None]
        dist = jnp.sqrt(jnp.sum(r * r, -1))
        return r, dist

    def mean(self, x):
        _, dist = self._parts(x)
        return jnp.min(dist, 1) - self.radius

    def gradient(self, x):
        r, dist = self._parts(x)
        k = jnp.argmin(dist, 1)
        rk = jnp.take_along_axis(r, k[:, None, None], 1)[:, 0]
        return rk / jnp.maximum(jnp.linalg.norm(rk, axis=1, keepdims=True), 1e-12)


@functools.cache
def sphere_model():
    pts, nrm = fibonacci_sphere(200)
    return GPISP.fit(pts, nrm, hyperparameters="rule")


@functools.cache
def cap_model():
    """A sphere observed everywhere but on its bottom cap (z < -0.02)."""
    pts, nrm = fibonacci_sphere(200)
    keep = pts[:, 2] > -0.02
    return GPISP.fit(pts[keep], nrm[keep], capacity=200, hyperparameters="rule")   # the sphere's shapes: compiled code is shared


@functools.cache
def circle_model():
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    pts = R * np.stack([np.cos(ang), np.sin(ang)], 1)
    return GPISP.fit(pts, pts / R, hyperparameters="rule")


@functools.cache
def sphere_meshes():
    """(full marching cubes, narrow band) of the sphere model at 32 nodes per axis."""
    model = sphere_model()
    return marching_cubes(model, resolution=32), narrow_band(model, 32)


def hausdorff(a, b):
    return max(cKDTree(a).query(b)[0].max(), cKDTree(b).query(a)[0].max())
