"""Saving and loading a GPISP: bit-for-bit round trips with the constant and the
ellipsoid prior, the loaded model answers like the saved one, bad files are ValueErrors."""

import numpy as np
import pytest

from gpjax_isp import GPISP
from gpjax_isp.model_files import load_model, save_model
from gpjax_isp.priors import Ellipsoid
from tests.reference import assert_same_pytree


def test_roundtrip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(0)
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = 0.05 * u * np.array([1.5, 1.0, 0.7])
    prior = Ellipsoid.create(np.zeros(3), np.array([0.075, 0.05, 0.035]), amplitude=0.05)
    for model in (GPISP.fit(pts, u, width=0.03, bias=0.04, capacity=20),
                  GPISP.fit(pts, u, width=0.03, bias=0.04, prior=prior, capacity=16)):
        path = save_model(tmp_path / "m.npz", model)
        loaded = load_model(path)
        assert_same_pytree(model, loaded)
        x = rng.normal(scale=0.05, size=(7, 3))
        np.testing.assert_array_equal(model.variance(x), loaded.variance(x))
        grown = loaded.add(pts[:2] * 1.1, u[:2])               # and it keeps working
        assert int(grown.count) == 14
    assert isinstance(loaded.prior, Ellipsoid)


def test_bad_model_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_model(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="readable"):
        load_model(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", points=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="format"):
        load_model(tmp_path / "other.npz")
    np.savez(tmp_path / "partial.npz", format=np.asarray(1), points=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="lacks"):
        load_model(tmp_path / "partial.npz")
    model = GPISP.fit(np.eye(3) * 0.05, np.eye(3), width=0.03, bias=0.04)
    with np.load(save_model(tmp_path / "real.npz", model)) as f:
        data = {k: f[k] for k in f.files}
    np.savez(tmp_path / "evil.npz", **data, **{"prior.class": np.asarray("os:system")})
    with pytest.raises(ValueError, match="not a gpjax_isp class"):
        load_model(tmp_path / "evil.npz")
    np.savez(tmp_path / "foreign.npz", **{**data, "model.class": np.asarray("SparseGP")})
    with pytest.raises(ValueError, match="unknown model class 'SparseGP'"):
        load_model(tmp_path / "foreign.npz")
    with pytest.raises(TypeError, match="model"):
        save_model(tmp_path / "x.npz", {"points": 1})
    with pytest.raises(ValueError, match="npz"):
        save_model(tmp_path / "x.json", model)


def test_methods_and_meta_say_what_the_file_holds(tmp_path):
    import json

    import jax
    import jax.numpy as jnp

    from gpjax_isp.model_files import read_meta
    from gpjax_isp.runtime import package_version

    model = GPISP.fit(np.eye(3) * 0.05, np.eye(3), width=0.03, bias=0.04, capacity=8)
    path = model.save(tmp_path / "m.npz")
    assert_same_pytree(model, GPISP.load(path))
    meta = read_meta(path)
    assert meta["version"] == package_version() and meta["format"] == 1
    assert (meta["dim"], meta["capacity"], meta["points"], meta["ok"]) == (3, 8, 3, True)
    hyper = meta["hyperparameters"]
    assert hyper["width"] == pytest.approx(0.03) and hyper["bias"] == pytest.approx(0.04) and hyper["prior"] is None
    assert hyper["prior_variance"] == pytest.approx(float(model.kernel.prior_variance))
    with np.load(path) as f:  # plain JSON for other tools
        assert json.loads(str(f["meta"])) == meta
    batch = jax.vmap(lambda w: model.with_hyperparameters(width=w))(jnp.array([0.02, 0.03]))
    with pytest.raises(TypeError, match="batch"):
        batch.save(tmp_path / "b.npz")
    with pytest.raises(ValueError, match="npz"):
        model.save(tmp_path / "m.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # nothing half-written
