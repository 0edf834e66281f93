"""Property-based tests (hypothesis): whatever contact arrays or contact files come in,
the outcome is a documented error (ValueError / TypeError naming the input) or a model
whose mean is finite and whose variance lies in [0, prior variance]."""

import string

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

from gpjax_isp import GPISP  # noqa: E402
from gpjax_isp.io.contacts import load_contacts  # noqa: E402

CAPACITY = 12  # one compiled shape for every drawn model
FLOATS = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False, width=64)
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _check(model, rng):
    x = rng.uniform(-0.4, 0.4, size=(32, model.dim))
    m, v = np.asarray(model.mean(x)), np.asarray(model.variance(x))
    assert np.all(np.isfinite(m))
    assert np.all(v >= 0) and np.all(v <= float(model.prior_variance) * (1 + 1e-9))


@SETTINGS
@given(pts=hnp.arrays(np.float64, st.tuples(st.integers(1, CAPACITY), st.just(3)), elements=FLOATS),
       nrm=hnp.arrays(np.float64, st.tuples(st.just(CAPACITY), st.just(3)),
                      elements=st.floats(-1, 1, allow_nan=False, width=64)),
       noise=st.floats(0.0, 1e-2))
def test_fit_arrays_give_a_sound_model_or_a_named_error(pts, nrm, noise):
    try:
        model = GPISP.fit(pts, nrm[:len(pts)], width=0.04, bias=0.04, point_noise=noise, capacity=CAPACITY)
    except ValueError as err:
        assert any(name in str(err) for name in ("normal", "points", "positive definite", "noise")), err
        return
    _check(model, np.random.default_rng(0))


@SETTINGS
@given(text=st.text(alphabet=string.digits + ".,;-e \t\n#xyznoral_", max_size=200))
def test_contact_files_read_or_fail_with_a_value_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("c") / "c.csv"
    path.write_text(text)
    try:
        contacts = load_contacts(path)
    except ValueError as err:
        assert str(path) in str(err) or "contacts file" in str(err), err
        return
    assert contacts.points.ndim == 2 and contacts.points.shape[1] in (2, 3)
    assert np.all(np.isfinite(contacts.points))
    if contacts.normals is not None:
        assert contacts.normals.shape == contacts.points.shape
