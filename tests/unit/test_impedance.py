"""Impedance laws: published anchor values, shapes, table interpolation, the registry."""

import math
import pickle
import re
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import pytest
from pydantic import Field, ValidationError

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


@pytest.fixture
def registry():
    """Registrations made by a test are removed after it."""
    from coopcarry import impedance

    before = dict(impedance._REGISTRY)
    yield impedance
    impedance._REGISTRY.clear()
    impedance._REGISTRY.update(before)


class _Plain:
    """A plain class with annotated keyword parameters.

    The first line above is its doc; this one is not.
    """

    def __init__(
        self,
        gain: Annotated[float, Field(ge=0.0)] = 1.0,
        *,
        times_s: tuple[float, ...] = (0.0, 1.0),
        pair: tuple[float, float] = (0.1, 0.2),
        level: float,
    ) -> None:
        self.gain, self.times_s, self.pair, self.level = gain, times_s, pair, level

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        return self.level + self.gain, 0.0


def test_a_registered_law_is_found_built_and_validated_by_its_name(registry):
    entry = register_law("test_plain", _Plain, defaults={"level": 7.0})
    assert law_entry("test_plain") is entry and registered_laws()["test_plain"] is entry
    assert (entry.name, entry.cls, entry.doc) == (
        "test_plain",
        _Plain,
        "A plain class with annotated keyword parameters.",
    )
    law = make_law("test_plain", {"gain": 2.0, "times_s": [0, 0.5], "pair": [1, 2]})
    assert (law.gain, law.times_s, law.pair, law.level) == (2.0, (0.0, 0.5), (1.0, 2.0), 7.0)
    assert law.damping_stiffness(0.0, 0.0, 0.0, 0.0) == (9.0, 0.0)
    for bad in ({"gain": -1.0}, {"gain": math.inf}, {"gain": "2"}, {"other": 1.0},
                {"pair": [1.0, 2.0, 3.0]}, {"times_s": "01"}):  # fmt: skip
        with pytest.raises(ValidationError):
            entry.build(bad)
    assert entry.build(entry.params.model_validate({"gain": 3.0})).gain == 3.0
    # A required parameter without a default is required in the sub-table.
    bare = register_law("test_bare", _Plain)
    with pytest.raises(ValidationError, match="level"):
        bare.build({})
    assert bare.build({"level": 1.0}).level == 1.0


def test_registration_names_what_is_wrong(registry):
    for name in ("law", "rest", "virtual_mass_kg", "not-a-key", "1st"):
        msg = f"invalid law name {name!r} (a Python identifier, not law/rest/...)"
        with pytest.raises(ValueError, match=f"^{re.escape(msg)}$"):
            register_law(name, _Plain)
    with pytest.raises(
        ValueError, match=r"^law 'constant' is already registered \(pass replace=True\)$"
    ):
        register_law("constant", _Plain)
    with pytest.raises(
        TypeError, match=r"^law 'test_x': defaults for unknown parameters \['nope', 'zzz'\]$"
    ):
        register_law("test_x", _Plain, defaults={"zzz": 1, "nope": 2})

    class Star:
        def __init__(self, *args: float) -> None: ...

        def damping_stiffness(self, t_s, x_m, v_mps, f_n): ...

    with pytest.raises(
        TypeError, match=r"^law 'test_star': \*args/\*\*kwargs cannot be declared as scenario keys$"
    ):
        register_law("test_star", Star)

    class Unresolved:
        def __init__(self, c: "NoSuchType" = 1.0) -> None: ...  # noqa: F821

        def damping_stiffness(self, t_s, x_m, v_mps, f_n): ...

    msg = (
        "law 'test_unres': cannot read the parameter annotations: name 'NoSuchType' is not defined"
    )
    with pytest.raises(TypeError, match=f"^{re.escape(msg)}$"):
        register_law("test_unres", Unresolved)

    class NoAnnotation:
        def __init__(self, c=1.0) -> None: ...

        def damping_stiffness(self, t_s, x_m, v_mps, f_n): ...

    msg = (
        "law 'test_noann': parameter 'c' needs a type annotation (the scenario sub-table is "
        "validated against it)"
    )
    with pytest.raises(TypeError, match=f"^{re.escape(msg)}$"):
        register_law("test_noann", NoAnnotation)
    assert not {"test_x", "test_star", "test_unres", "test_noann"} & set(registered_laws())


def test_a_law_without_a_docstring_has_an_empty_doc_unless_given_one(registry):
    class Quiet:
        def __init__(self, c: float = 1.0) -> None: ...

        def damping_stiffness(self, t_s, x_m, v_mps, f_n): ...

    assert register_law("test_quiet", Quiet).doc == ""
    assert register_law("test_quiet", Quiet, doc="told", replace=True).doc == "told"
    assert register_law("test_quiet", Quiet, doc="", replace=True).doc == ""


def test_a_plugin_that_failed_to_load_is_named_with_its_error(registry, monkeypatch):
    monkeypatch.setitem(registry._ENTRY_POINT_ERRORS, "test_broken", "pkg.mod:Law: ImportError: x")
    assert registry.broken_law("test_broken") == "pkg.mod:Law: ImportError: x"
    assert registry.broken_law("constant") is None
    msg = (
        "impedance law 'test_broken' is installed but failed to load (pkg.mod:Law: ImportError: x)"
    )
    with pytest.raises(KeyError, match=re.escape(msg)):
        law_entry("test_broken")


@pytest.mark.parametrize("name", ["constant", "proposed", "arbitrary", "velocity_switched",
                                  "damping_decay", "intention_damping"])  # fmt: skip
def test_a_law_pickles_to_an_equal_law_with_its_fast_path(name):
    """Process pools pickle laws: the copy is equal, gives the same values and has its float
    path back (the closure itself does not pickle)."""
    law = make_law(name)
    if name == "proposed":
        law = ScheduleLaw(c0_nspm=90.0, c_inf_nspm=20.0, k0_npm=30.0, k_inf_npm=1.0, tau_s=0.1)
    copy = pickle.loads(pickle.dumps(law))
    assert type(copy) is type(law) and copy == law
    assert ("damping_stiffness" in vars(copy)) == ("damping_stiffness" in vars(law))
    for t, v, f in ((0.0, 0.0, 0.0), (0.13, 0.03, 0.2), (1.0, -0.3, 5.0)):
        assert copy.damping_stiffness(t, 0.0, v, f) == law.damping_stiffness(t, 0.0, v, f)


def test_evaluate_passes_a_state_dependent_law_the_rest_state():
    """evaluate() is at rest (x = v = f = 0): velocity-switched damping is low there, intention
    damping nominal, over every time and in the shape of the times."""
    c, k = evaluate(make_law("velocity_switched"), [[0.0, 0.5], [1.0, 2.0]])
    assert c.tolist() == [16.0] * 4 and k.tolist() == [0.0] * 4
    c, _ = evaluate(make_law("intention_damping"), [0, 1, 2])
    assert c.tolist() == [30.0] * 3 and c.dtype == np.float64


def test_the_schedule_before_onset_and_exactly_at_it_is_the_onset_value():
    for t in (-1.0, -1e-9, 0.0, -3, 0):
        assert exponential_schedule(t, 100.0, 16.0, 0.09) == 100.0
    assert exponential_schedule(0.09, 100.0, 16.0, 0.09) == pytest.approx(16.0 + 84.0 / math.e)


def test_schedule_rules_are_named():
    cases = [
        (dict(shape="table", time_s=[0.0], damping_nspm=[1.0], stiffness_npm=[0.0]),
         "shape = 'table' needs >= 2 points in time_s"),
        (dict(shape="table", time_s=[0.0, 1.0], damping_nspm=[1.0], stiffness_npm=[0.0, 0.0]),
         "time_s, damping_nspm and stiffness_npm must have the same length"),
        (dict(shape="table", time_s=[0.0, 0.0], damping_nspm=[1.0, 2.0], stiffness_npm=[0.0, 0.0]),
         "time_s must be strictly increasing"),
        (dict(shape="cubic"), "unknown shape 'cubic'; valid: exponential, linear, table"),
    ]  # fmt: skip
    for kw, msg in cases:
        with pytest.raises(ValueError, match=f"^{re.escape(msg)}$"):
            ScheduleLaw(**kw)
    ok = ScheduleLaw(
        shape="table", time_s=[0.0, 1.0], damping_nspm=[1.0, 2.0], stiffness_npm=[0.0, 3.0]
    )
    assert ok.damping_stiffness(0.5, 0.0, 0.0, 0.0) == (1.5, 1.5)


@pytest.mark.parametrize(("name", "fast"), [("constant", True), ("proposed", True),
                         ("arbitrary", False), ("velocity_switched", True),
                         ("damping_decay", True), ("intention_damping", True)])  # fmt: skip
def test_the_built_in_laws_with_a_float_fast_path_have_it_on_the_instance(name, fast):
    """The 1 kHz loop calls a law three times per tick: those with a float fast path carry it
    as an instance attribute (the linear ramp has none)."""
    assert ("damping_stiffness" in vars(make_law(name))) is fast


def test_evaluate_runs_the_schedule_over_its_times():
    c, k = evaluate(make_law("proposed"), [0.0, 0.09, -1.0])
    assert c.tolist() == pytest.approx([100.0, 16.0 + 84.0 / math.e, 100.0], rel=1e-15)
    assert k.tolist() == pytest.approx([50.0, 50.0 / math.e, 50.0], rel=1e-15)


def test_a_required_parameter_is_missing_not_invalid(registry):
    bare = register_law("test_bare2", _Plain)
    with pytest.raises(ValidationError) as info:
        bare.build({})
    assert [(e["type"], e["loc"]) for e in info.value.errors()] == [("missing", ("level",))]


class _EntryPoint:
    def __init__(self, name, value, load):
        self.name, self.value, self._load = name, value, load
        self.loads = 0

    def load(self):
        self.loads += 1
        return self._load()


def test_installed_plugins_are_registered_once_and_a_broken_one_is_named(registry, monkeypatch):
    """Entry points of the group ``coopcarry.laws``: a good one is registered under its name,
    one that fails to load is remembered with its error, one named like a registered law is
    left alone, and the scan runs once."""
    import importlib.metadata

    def broken():
        raise ImportError("no module named 'labs_law'")

    eps = [
        _EntryPoint("constant", "pkg.other:Constant", lambda: _Plain),
        _EntryPoint("test_ep_good", "pkg.good:Law", lambda: _Plain),
        _EntryPoint("test_ep_bad", "labs_law:Law", broken),
    ]
    groups = []

    def entry_points(*, group):
        groups.append(group)
        return eps

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    monkeypatch.setattr(registry, "_ENTRY_POINT_ERRORS", {})
    laws = registered_laws()
    assert groups == ["coopcarry.laws"]
    assert laws["test_ep_good"].cls is _Plain and laws["test_ep_good"].name == "test_ep_good"
    assert laws["constant"].cls is ConstantLaw and eps[0].loads == 0
    assert "test_ep_bad" not in laws
    assert registry.broken_law("test_ep_bad") == (
        "labs_law:Law: ImportError: no module named 'labs_law'"
    )
    registered_laws()
    law_entry("test_ep_good")
    assert groups == ["coopcarry.laws"] and eps[1].loads == 1  # scanned once
