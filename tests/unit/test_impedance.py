"""Impedance laws: published anchor values, shapes, table interpolation, registry."""

import numpy as np
import pytest

from coopcarry.impedance import (
    ConstantLaw,
    ExponentialLaw,
    LinearRampLaw,
    TabulatedLaw,
    make_law,
)


def test_constant_law_is_the_papers():
    law = ConstantLaw()
    assert law.damping_stiffness(0.0) == law.damping_stiffness(5.0) == (16.0, 0.0)
    assert law.uses_rest_state is False


def test_exponential_anchor_values():
    law = ExponentialLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    assert law.damping_stiffness(0.0) == (100.0, 50.0)
    c, k = law.damping_stiffness(0.4)
    # "near zero after 0.4 s": less than 2 % of the excess is left.
    assert (c - 16.0) / 84.0 < 0.02 and k / 50.0 < 0.02
    c_tau, _ = law.damping_stiffness(0.09)
    assert c_tau == pytest.approx(16.0 + 84.0 / np.e)


def test_linear_ramp_reaches_low_values_at_0_2_s():
    law = LinearRampLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, ramp_s=0.2)
    assert law.damping_stiffness(0.1) == pytest.approx((58.0, 25.0))
    assert law.damping_stiffness(0.2) == pytest.approx((16.0, 0.0))
    assert law.damping_stiffness(1.0) == pytest.approx((16.0, 0.0))


def test_table_matches_numpy_interp_and_holds_ends():
    ts, cs, ks = (0.0, 0.1, 0.4), (100.0, 40.0, 16.0), (60.0, 10.0, 0.0)
    law = TabulatedLaw(ts, cs, ks)
    t = np.linspace(-0.1, 0.6, 71)
    scalar = np.array([law.damping_stiffness(float(x)) for x in t])
    assert np.allclose(scalar[:, 0], np.interp(t, ts, cs), rtol=0, atol=1e-12)
    assert np.allclose(scalar[:, 1], np.interp(t, ts, ks), rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        TabulatedLaw((0.0, 0.0), (1.0, 1.0), (0.0, 0.0))


def test_vectorised_evaluate_matches_scalar():
    law = ExponentialLaw(c0_nspm=90.0, c_inf_nspm=10.0, k0_npm=30.0, k_inf_npm=5.0, tau_s=0.05)
    t = np.linspace(0, 0.5, 11)
    c, k = law.evaluate(t)
    assert c == pytest.approx([law.damping_stiffness(x)[0] for x in t])
    assert k == pytest.approx([law.damping_stiffness(x)[1] for x in t])


def test_registry_names_valid_laws():
    with pytest.raises(KeyError, match="arbitrary, constant, proposed"):
        make_law("spring", {})
    law = make_law("constant", {"damping_nspm": 20.0, "stiffness_npm": 1.0})
    assert law.damping_stiffness(0.3) == (20.0, 1.0)
