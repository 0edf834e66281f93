"""Convex parts of a solid along grid blocks: an L keeps its notch, the parts cover the
solid and stay in their blocks, the faces point outward, bad arguments are named."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from gpjax_isp.geometry.decomposition import convex_parts
from gpjax_isp.geometry.meshing import NoSurfaceError
from gpjax_isp.shapes import Box, Sphere

ARMS = (Box.create([0.0, -0.04, 0.025], [0.07, 0.02, 0.025], scale=1.0),   # 14 x 4 x 5 cm
        Box.create([0.05, 0.025, 0.025], [0.02, 0.045, 0.025], scale=1.0))  # 4 x 9 x 5 cm
BOUNDS = np.array([[-0.09, -0.08, -0.01], [0.09, 0.09, 0.06]])
NOTCH = np.array([0.0, 0.0, 0.025])  # between the arms: outside the L, inside its hull


class LBlock:
    """The union of the two boxes: m = min of their potentials (exact outside)."""

    dim = 3

    def mean(self, x):
        return jnp.minimum(ARMS[0].mean(x), ARMS[1].mean(x))

    def gradient(self, x):
        m0, m1 = ARMS[0].mean(x), ARMS[1].mean(x)
        return jnp.where((m0 <= m1)[:, None], ARMS[0].gradient(x), ARMS[1].gradient(x))


def inside_l(x):
    return np.asarray(LBlock().mean(jnp.asarray(x))) <= 0


def inside_any(parts, x):
    return np.any([Delaunay(p.vertices).find_simplex(x) >= 0 for p in parts], axis=0)


@functools.cache
def l_parts(merge: float):
    return convex_parts(LBlock(), BOUNDS, 37, block_size=0.02, merge_fraction=merge)


@pytest.mark.parametrize("merge", [0.0, 0.05])
def test_an_l_keeps_its_notch_and_the_parts_cover_it(merge):
    parts = l_parts(merge)
    x = np.random.default_rng(0).uniform(BOUNDS[0], BOUNDS[1], size=(20000, 3))
    truth, covered = inside_l(x), inside_any(parts, x)
    iou = np.sum(truth & covered) / np.sum(truth | covered)
    assert iou > 0.9 and np.mean(covered[truth]) > 0.97
    assert not inside_any(parts, NOTCH[None])[0]
    hull = ConvexHull(np.concatenate([p.vertices for p in parts]))
    assert Delaunay(hull.points[hull.vertices]).find_simplex(NOTCH) >= 0  # one hull fills the notch
    volume = sum(p.volume for p in parts)
    if merge:  # merged: half the parts or fewer, each merge filling at most 5 % of its hull
        unmerged = l_parts(0.0)
        assert len(parts) <= len(unmerged) / 2
        assert volume <= 1.05 * sum(p.volume for p in unmerged)
    assert volume == pytest.approx(0.14 * 0.04 * 0.05 + 0.04 * 0.09 * 0.05, rel=0.1)
    for p in parts:
        a, b, c = (p.vertices[p.faces[:, k]] for k in range(3))
        signed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6  # outward faces: positive volume
        assert signed == pytest.approx(p.volume, rel=1e-9) and p.volume > 0


def test_a_nearly_convex_solid_is_one_part_its_hull():
    ball = Sphere.create([0.01, 0.0, 0.02], 0.04)
    parts = convex_parts(ball, np.array([[-0.05, -0.05, -0.03], [0.07, 0.05, 0.07]]), 41)
    assert len(parts) == 1 and parts[0].volume == pytest.approx(4 / 3 * np.pi * 0.04 ** 3, rel=0.03)
    assert len(convex_parts(ball, np.array([[-0.05, -0.05, -0.03], [0.07, 0.05, 0.07]]), 41,
                            merge_fraction=0.0)) > 1  # no slack: the blocks' parts stay apart


def test_one_block_is_the_hull_of_the_solid_and_bad_arguments_are_named():
    one = convex_parts(LBlock(), BOUNDS, 19, block_size=1.0)
    assert len(one) == 1 and inside_any(one, NOTCH[None])[0]
    for bad in (0.0, -0.01, np.nan, "2", True):
        with pytest.raises(ValueError, match="block_size"):
            convex_parts(LBlock(), BOUNDS, 19, block_size=bad)
    for bad in (-0.1, np.inf, None):
        with pytest.raises(ValueError, match="merge_fraction"):
            convex_parts(LBlock(), BOUNDS, 19, merge_fraction=bad)
    far = np.array([[0.3, 0.3, 0.3], [0.4, 0.4, 0.4]])
    with pytest.raises(NoSurfaceError):
        convex_parts(LBlock(), far, 9)


def test_a_float32_belief_gives_the_same_solid():
    """Tolerance: the grid values in float32 move the zero surface by float32 rounding, so
    the unmerged parts' total volume agrees with float64's within 0.1 %; merging may then
    take another order, each merge filling up to 5 % of its hull."""
    from gpjax_isp import GPISP
    from gpjax_isp.validation import cast_floats

    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    out = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    ring = GPISP.fit(np.concatenate([0.06 * out, 0.03 * out, 0.045 * out + [0, 0, 0.03]]),
                     np.concatenate([out, -out, np.tile([0.0, 0.0, 1.0], (24, 1))]), width=0.02, bias=0.02)
    box = np.array([[-0.08, -0.08, 0.001], [0.08, 0.08, 0.05]])
    models = (ring, cast_floats(ring, jnp.float32))
    volumes = [sum(p.volume for p in convex_parts(m, box, 32, merge_fraction=0.0)) for m in models]
    assert volumes[1] == pytest.approx(volumes[0], rel=1e-3)
    merged = [sum(p.volume for p in convex_parts(m, box, 32)) for m in models]
    assert merged[1] == pytest.approx(merged[0], rel=0.05)
    parts = convex_parts(cast_floats(ring, jnp.float32), box, 32)
    assert len(parts) > 2 and all(np.all(np.isfinite(p.vertices)) for p in parts)
    assert not inside_any(parts, np.array([[0.0, 0.0, 0.015]]))[0]  # the ring's hole stays open
