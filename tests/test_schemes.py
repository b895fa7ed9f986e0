"""Face-flux weights: Bernoulli function and the SG / upwind / central schemes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fpe.engine.schemes import bernoulli, face_weights


def _bernoulli_reference(z):
    # direct formula in extended precision where it is well conditioned
    z = np.asarray(z, dtype=np.longdouble)
    return np.asarray(z / np.expm1(z), dtype=float)


def test_bernoulli_values():
    assert bernoulli(np.array([0.0]))[0] == 1.0
    z = np.array([-30.0, -2.0, -1e-3, 1e-3, 0.5, 3.0, 30.0])
    # away from 0 the reference is accurate to a few ulp; allow 1e-13 relative
    np.testing.assert_allclose(bernoulli(z), _bernoulli_reference(z), rtol=1e-13)


def test_bernoulli_is_continuous_across_the_series_switch():
    # |z| < 1e-6 uses 1 - z/2 + z^2/12 (truncation ~ z^4/720 ~ 1e-27), the
    # exact branch just outside it loses ~ eps/|z| ~ 1e-10 to cancellation in expm1
    eps = 1e-6
    z = np.array([-eps * (1 + 1e-9), -eps * (1 - 1e-9), eps * (1 - 1e-9), eps * (1 + 1e-9)])
    b = bernoulli(z)
    np.testing.assert_allclose(b[:2], b[0], rtol=1e-9)
    np.testing.assert_allclose(b[2:], b[2], rtol=1e-9)


def test_bernoulli_extreme_arguments_do_not_raise():
    # np.seterr(all="raise") is active: overflow/underflow would raise here
    z = np.array([-800.0, -50.0, 50.0, 800.0])
    b = bernoulli(z)
    assert b[0] == pytest.approx(800.0, rel=1e-15)  # B(z) -> -z for z -> -inf (e^-800 = 0)
    assert b[-1] == 0.0  # z e^-z underflows to 0, the correct limit
    assert np.all(np.isfinite(b)) and np.all(b >= 0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-700, 700))
def test_bernoulli_identity(z):
    # B(-z) - B(z) = z exactly in real arithmetic; the two branches keep it to
    # a few ulp of max(|z|, 1)
    b = bernoulli(np.array([-z, z]))
    assert b[0] - b[1] == pytest.approx(z, abs=4e-15 * max(abs(z), 1.0))
    assert np.all(b > 0) or abs(z) > 700


def test_sg_reproduces_zero_flux_profile():
    # alpha/gamma = B(-Pe)/B(Pe) = exp(Pe): the zero-flux ratio psi_R/psi_L of
    # constant V/D.  Relative round-off only.
    v = np.array([-3.0, -0.1, 0.0, 0.2, 5.0])
    d = np.full(5, 0.4)
    dist = 0.25
    alpha, gamma = face_weights(v, d, dist, "sg")
    np.testing.assert_allclose(alpha / gamma, np.exp(v * dist / d), rtol=1e-14)


def test_sg_limits():
    v = np.array([-2.0, 1.5])
    # D = 0: pure upwind (exact)
    a, g = face_weights(v, np.zeros(2), 0.1, "sg")
    np.testing.assert_array_equal(a, [0.0, 1.5])
    np.testing.assert_array_equal(g, [2.0, 0.0])
    # Pe -> 0: central differences; B(+-Pe) = 1 -+ Pe/2 + O(Pe^2), so the
    # difference to central is (D/d) Pe^2/12 = 1e-12 * 10/12 here
    small = np.array([1e-6, -1e-6])
    a, g = face_weights(small, np.ones(2), 0.1, "sg")
    ac, gc = face_weights(small, np.ones(2), 0.1, "central")
    np.testing.assert_allclose(a, ac, rtol=1e-11)
    np.testing.assert_allclose(g, gc, rtol=1e-11)


def test_upwind_and_central_formulas():
    v, d, dist = np.array([-1.0, 2.0]), np.array([0.5, 0.5]), 0.5
    a, g = face_weights(v, d, dist, "upwind")
    np.testing.assert_array_equal(a, [1.0, 3.0])
    np.testing.assert_array_equal(g, [2.0, 1.0])
    a, g = face_weights(v, d, dist, "central")
    np.testing.assert_array_equal(a, [0.5, 2.0])
    np.testing.assert_array_equal(g, [1.5, 0.0])


def test_zero_dimensional_inputs_stay_arrays():
    # a 1-D grid's boundary face reaches face_weights as 0-d arrays
    for scheme in ("sg", "upwind", "central"):
        a, g = face_weights(np.asarray(0.3), np.asarray(0.2), np.asarray(0.05), scheme)
        assert np.shape(a) == () and np.isfinite(a) and np.isfinite(g)


@settings(max_examples=150, deadline=None)
@given(
    v=st.floats(-1e3, 1e3),
    d=st.one_of(st.just(0.0), st.floats(1e-8, 1e3)),
    dist=st.floats(1e-4, 10.0),
    scheme=st.sampled_from(["sg", "upwind"]),
)
def test_sg_and_upwind_weights_are_nonnegative(v, d, dist, scheme):
    a, g = face_weights(np.array([v]), np.array([d]), dist, scheme)
    assert a[0] >= 0 and g[0] >= 0
    # the flux of a constant density is the velocity: alpha - gamma = V
    # (exact for upwind; B(-Pe) - B(Pe) = Pe keeps it to round-off for SG)
    assert a[0] - g[0] == pytest.approx(v, abs=1e-12 * (abs(v) + d / dist))


def test_unknown_scheme_suggests_a_name():
    from fpe.engine.errors import ParameterError

    with pytest.raises(ParameterError, match=r"scheme.*'sg'.*did you mean 'upwind'"):
        face_weights(np.zeros(1), np.zeros(1), 1.0, "upwnd")


def test_sg_weights_near_the_underflow_threshold_do_not_raise():
    # Pe ~ 707 with D/d = 1e-5: (D/d) B(Pe) ~ 6e-310 is subnormal; it must
    # come out as a tiny non-negative number, not a FloatingPointError.
    a, g = face_weights(np.array([0.00707, -0.00707]), np.array([1e-5, 1e-5]), 1.0, "sg")
    assert 0.0 <= g[0] < 1e-300 and 0.0 <= a[1] < 1e-300
    assert a[0] == pytest.approx(0.00707, rel=1e-12)  # ~ V, the upwind limit
