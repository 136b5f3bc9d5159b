"""Impedance laws: published anchor values, shapes, table interpolation, the registry."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from coopcarry.impedance import (
    ConstantLaw,
    ScheduleLaw,
    evaluate,
    exponential_schedule,
    law_entry,
    make_law,
    register_law,
    registered_laws,
)


def ds(law, t):
    return law.damping_stiffness(t, 0.0, 0.0, 0.0)


def test_constant_law_is_the_papers():
    law = ConstantLaw()
    assert ds(law, 0.0) == ds(law, 5.0) == (16.0, 0.0)
    assert law.uses_rest_state is False


def test_exponential_anchor_values():
    law = ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    assert ds(law, 0.0) == (100.0, 50.0)
    assert ds(law, -1.0) == (100.0, 50.0)  # before onset: the onset values
    c, k = ds(law, 0.4)
    # "near zero after 0.4 s": less than 2 % of the excess is left.
    assert (c - 16.0) / 84.0 < 0.02 and k / 50.0 < 0.02
    c_tau, k_tau = ds(law, 0.09)
    assert c_tau == pytest.approx(16.0 + 84.0 / math.e, rel=1e-15)
    assert k_tau == pytest.approx(50.0 / math.e, rel=1e-15)


def test_linear_ramp_reaches_low_values_at_0_2_s():
    law = ScheduleLaw(
        shape="linear", c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, ramp_s=0.2
    )
    assert ds(law, 0.1) == pytest.approx((58.0, 25.0))
    assert ds(law, 0.2) == pytest.approx((16.0, 0.0))
    assert ds(law, 1.0) == pytest.approx((16.0, 0.0))
    assert ds(law, -0.1) == pytest.approx((100.0, 50.0))


def test_table_matches_numpy_interp_and_holds_ends():
    ts, cs, ks = [0.0, 0.1, 0.4], [100.0, 40.0, 16.0], [60.0, 10.0, 0.0]
    law = ScheduleLaw(shape="table", time_s=ts, damping_nspm=cs, stiffness_npm=ks)
    t = np.linspace(-0.1, 0.6, 71)
    scalar = np.array([ds(law, float(x)) for x in t])
    assert np.allclose(scalar[:, 0], np.interp(t, ts, cs), rtol=0, atol=1e-12)
    assert np.allclose(scalar[:, 1], np.interp(t, ts, ks), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="strictly increasing"):
        ScheduleLaw(shape="table", time_s=[0.0, 0.0], damping_nspm=[1, 1], stiffness_npm=[0, 0])
    with pytest.raises(ValueError, match=">= 2 points"):
        ScheduleLaw(shape="table", time_s=[0.0], damping_nspm=[1.0], stiffness_npm=[0.0])


@pytest.mark.parametrize("shape", ["exponential", "linear", "table"])
def test_array_path_equals_the_float_path(shape):
    """The batch (array) path and the 1 kHz float path are two implementations: they agree."""
    law = ScheduleLaw(
        shape=shape, c0_nspm=90.0, c_inf_nspm=10.0, k0_npm=30.0, k_inf_npm=5.0, tau_s=0.05,
        ramp_s=0.15, time_s=[0.0, 0.05, 0.3], damping_nspm=[90, 40, 10], stiffness_npm=[30, 9, 5],
    )  # fmt: skip
    t = np.linspace(-0.05, 0.5, 12)
    c, k = law.damping_stiffness(t, np.zeros(12), np.zeros(12), np.zeros(12))
    assert c.shape == k.shape == (12,)
    floats = [ds(law, float(x)) for x in t]
    assert np.allclose(c, [f[0] for f in floats], rtol=1e-14, atol=0)
    assert np.allclose(k, [f[1] for f in floats], rtol=1e-14, atol=0)


def test_exponential_schedule_is_the_closed_form():
    t = np.array([0.0, 0.01, 0.1, 1.0])
    assert np.allclose(exponential_schedule(t, 100.0, 16.0, 0.09), 16 + 84 * np.exp(-t / 0.09))
    assert exponential_schedule(0.1, 100.0, 16.0, 0.09) == pytest.approx(
        16 + 84 * math.exp(-0.1 / 0.09), rel=1e-15
    )


def test_evaluate_gives_arrays_for_every_law():
    c, k = evaluate(ConstantLaw(20.0, 3.0), [0.0, 0.5, 1.0])
    assert c.tolist() == [20.0, 20.0, 20.0] and k.tolist() == [3.0, 3.0, 3.0]


def test_registry_names_valid_laws():
    with pytest.raises(KeyError, match="arbitrary, constant, damping_decay, intention_damping, "):
        make_law("spring", {})
    law = make_law("constant", {"damping_nspm": 20.0, "stiffness_npm": 1.0})
    assert ds(law, 0.3) == (20.0, 1.0)
    # proposed and arbitrary: one class, different defaults (arbitrary is Fig. 13's ramp).
    assert make_law("arbitrary").shape == "linear" and make_law("proposed").shape == "exponential"


def test_builtin_parameters_are_checked_strictly():
    entry = law_entry("proposed")
    for bad in ({"c0_nspm": -1.0}, {"tau_s": 0.0}, {"c0_nspm": True}, {"c0_nspm": "1"},
                {"time_s": [0.0, math.nan]}, {"speed": 1.0}):  # fmt: skip
        with pytest.raises(Exception) as info:
            entry.params.model_validate(bad)
        assert type(info.value).__name__ == "ValidationError", bad


@dataclass(frozen=True)
class _VelocitySwitched:
    """Damping switched from low to high when decelerating (Ikeura & Inooka 1995 style)."""

    low_nspm: float = 10.0
    high_nspm: float = 60.0

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        # Decelerating: the force opposes the motion.
        decel = np.asarray(f_n) * np.asarray(v_mps) < 0
        c = np.where(decel, self.high_nspm, self.low_nspm)
        return (float(c), 0.0) if c.ndim == 0 else (c, np.zeros_like(c))


def test_plugin_registration_validates_its_sub_table():
    entry = register_law("test_switched", _VelocitySwitched, replace=True)
    try:
        assert "test_switched" in registered_laws()
        assert set(entry.params.model_fields) == {"low_nspm", "high_nspm"}
        law = entry.build({"high_nspm": 80.0})
        assert law.damping_stiffness(0.1, 0.0, 0.2, -1.0) == (80.0, 0.0)
        assert law.damping_stiffness(0.1, 0.0, 0.2, 1.0) == (10.0, 0.0)
        c, _ = law.damping_stiffness(np.zeros(2), np.zeros(2), np.array([0.2, 0.2]),
                                     np.array([-1.0, 1.0]))  # fmt: skip
        assert c.tolist() == [80.0, 10.0]
        with pytest.raises(Exception, match="high_nspm"):
            entry.build({"high_nspm": "x"})
        with pytest.raises(ValueError, match="already registered"):
            register_law("test_switched", _VelocitySwitched)
    finally:
        from coopcarry import impedance

        impedance._REGISTRY.pop("test_switched", None)


def test_plugin_without_annotations_or_protocol_is_refused():
    class NoAnnotation:
        def __init__(self, c=1.0):
            self.c = c

        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            return self.c, 0.0

    with pytest.raises(TypeError, match="needs a type annotation"):
        register_law("test_noann", NoAnnotation)

    class NoMethod:
        pass

    with pytest.raises(TypeError, match="damping_stiffness"):
        register_law("test_nomethod", NoMethod)
    assert "test_noann" not in registered_laws()
