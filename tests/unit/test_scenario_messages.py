"""Scenario input that breaks a rule: the whole one-line message (file, key, rule) for each kind
of mistake, and the override and file-reading paths a user's typing goes through."""

import copy
import math
import re
from typing import Annotated

import pytest
from pydantic import AfterValidator, Field

from coopcarry.admittance import rk4_amplification
from coopcarry.errors import ScenarioError
from coopcarry.scenario import (
    LoadedScenario,
    apply_overrides,
    as_loaded,
    from_data,
    load,
    override_pairs,
    parse_override,
    read_toml,
    validate,
)

from ..conftest import SCENARIOS


def _error(fn, *args, **kw) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        fn(*args, **kw)
    assert "\n" not in str(info.value)
    return info.value


def _register(monkeypatch, name: str, cls: type) -> None:
    """Register the plug-in law ``cls`` as ``name`` for one test."""
    from coopcarry import impedance

    entry = impedance.LawEntry(name, cls, impedance.params_model(cls, name=name))
    monkeypatch.setitem(impedance._REGISTRY, name, entry)


def _says(err: ScenarioError, source: str, key: str, rule: str) -> None:
    assert (err.source, err.key, err.rule) == (source, key, rule)
    assert str(err) == f"{source}: {key or '<top level>'}: {rule}"


# --- each kind of schema error --------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "key", "rule"),
    [
        ({}, "name", "is required"),
        ({"name": "x", "seed": "7"}, "seed", "must be an integer, got '7'"),
        ({"name": 3}, "name", "must be a string, got 3"),
        ({"name": "x", "duration_s": "long"}, "duration_s", "must be a number, got 'long'"),
        ({"name": "x", "safety": {"fault_monitor": 1}}, "safety.fault_monitor",
         "must be true or false, got 1"),
        ({"name": "x", "plan": {"movements": {"to_m": 0.1}}}, "plan.movements",
         "must be a list, got {'to_m': 0.1}"),
        ({"name": "x", "scene": 5}, "scene", "must be a table, got 5"),
        ({"name": "x", "duration_s": math.inf}, "duration_s", "must be finite, got inf"),
        ({"name": "x", "duration_s": 0.0}, "duration_s", "must be > 0, got 0.0"),
        ({"name": "x", "duration_s": 601.0}, "duration_s", "must be <= 600, got 601.0"),
        ({"name": "x", "seed": -1}, "seed", "must be >= 0, got -1"),
        ({"name": "x", "scene": {"grip_stiffness_npm": 2e6}}, "scene.grip_stiffness_npm",
         "must be <= 1e+06, got 2000000.0"),
        ({"name": "x", "plan": {"leader": "both"}}, "plan.leader",
         "must be one of human, robot; got 'both'"),
        ({"name": "x", "plan": {"movements": []}}, "plan.movements", "needs at least 1 entries"),
        ({"name": "x", "plan": {"perturbation": {"band_hz": [1.0, 2.0, 3.0]}}},
         "plan.perturbation.band_hz", "takes at most 2 entries"),
        ({"name": "x", "plan": {"movements": [{"to_m": 0.1, "duration_s": 1.0}, {"to_m": 0.0}]}},
         "plan.movements[1].duration_s", "is required"),
    ],
)  # fmt: skip
def test_each_kind_of_mistake_has_its_own_rule(data, key, rule):
    _says(_error(validate, data, source="f.toml"), "f.toml", key, rule)


def test_an_unknown_key_lists_the_valid_ones_of_its_own_table():
    err = _error(validate, {"name": "x", "safety": {"tank": {"enable": True}}})
    assert err.key == "safety.tank.enable"
    valid = re.fullmatch(r"unknown key \(valid here: (.*)\)", err.rule).group(1).split(", ")
    assert "enabled" in valid and valid == sorted(valid) and "enable" not in valid
    err = _error(validate, {"name": "x", "robot": {"impedance": {"sprung": {}}}})
    valid = re.fullmatch(r"unknown key \(valid here: (.*)\)", err.rule).group(1).split(", ")
    assert {"law", "rest", "virtual_mass_kg", "proposed", "constant", "damping_decay"} <= set(valid)
    err = _error(
        validate,
        {"name": "x", "plan": {"movements": [{"to_m": 0.1, "to": 0.1, "duration_s": 1.0}]}},
    )
    assert err.key == "plan.movements[0].to"
    assert err.rule == "unknown key (valid here: duration_s, hold_s, to_m)"


# --- the admittance must not diverge --------------------------------------------------------


def test_an_impedance_the_admittance_cannot_integrate_is_named_with_its_values():
    advice = (
        "stable needs dt c/m < 2.785 and dt sqrt(k/m) < 2.828): lower the damping or stiffness, "
        "or raise robot.impedance.virtual_mass_kg"
    )
    g = float(rk4_amplification(1.0, 3000.0, 0.0, 1e-3))
    err = _error(
        validate, {"name": "x", "robot": {"impedance": {"rest": {"damping_nspm": 3000.0}}}}
    )
    _says(err, "<scenario>", "robot.impedance.rest",
          "the admittance (RK4 at 0.001 s, virtual mass 1 kg) diverges with damping 3000 N s/m "
          f"and stiffness 0 N/m (growth {g:.3g} per period; {advice}")  # fmt: skip
    g = float(rk4_amplification(2.0, 6000.0, 50.0, 1e-3))
    data = {"name": "x", "robot": {"impedance": {"virtual_mass_kg": 2.0,
                                                 "proposed": {"c0_nspm": 6000.0}}}}  # fmt: skip
    _says(_error(validate, data), "<scenario>", "robot.impedance.proposed",
          "the admittance (RK4 at 0.001 s, virtual mass 2 kg) diverges with damping 6000 N s/m "
          f"and stiffness 50 N/m at t = 0 s after onset (growth {g:.3g} per period; "
          + advice)  # fmt: skip
    # Later in the movement: a linear ramp up to an unstable damping, passed 0.2 s after onset.
    data = {"name": "x", "robot": {"impedance": {"law": "arbitrary", "arbitrary": {
        "c0_nspm": 100.0, "c_inf_nspm": 3000.0, "k0_npm": 0.0, "k_inf_npm": 0.0}}}}  # fmt: skip
    # The message names the worst sampled point: the first sample on the 3000 N s/m plateau,
    # 9 x 14 s / 600 = 0.21 s after onset (times are sampled over the run, 601 of them).
    err = _error(validate, data)
    assert "diverges with damping 3000 N s/m and stiffness 0 N/m at t = 0.21 s after" in err.rule


def test_a_damping_that_rounds_to_zero_without_mass_is_refused_where_it_does():
    """Given as positive, evaluated as zero: c0 = 2e-16 with c_inf = 3 gives 3 + (c0 - 3) = 0
    at onset."""
    data = {"name": "x", "robot": {"impedance": {"virtual_mass_kg": 0.0, "proposed": {
        "c0_nspm": 2e-16, "c_inf_nspm": 3.0, "k0_npm": 0.0}}}}  # fmt: skip
    _says(
        _error(validate, data),
        "<scenario>",
        "robot.impedance.proposed",
        "damping must stay > 0 when virtual_mass_kg = 0 (it is 0 N s/m at t = 0 s after onset)",
    )


def test_a_law_of_scalars_only_is_left_to_the_loops_guard(monkeypatch):
    """A plug-in law that cannot take arrays is not sampled at validation (the loop's own
    divergence guard remains); the scenario is valid."""

    class ScalarOnly:
        def __init__(self, c: float = 20.0) -> None:
            self.c = c

        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            return float(self.c), 0.0

    _register(monkeypatch, "test_scalar", ScalarOnly)
    sc = validate({"name": "x", "robot": {"impedance": {"law": "test_scalar"}}})
    assert sc.robot.impedance.law == "test_scalar"


# --- overrides ------------------------------------------------------------------------------


def test_an_override_is_a_dotted_key_and_a_toml_value():
    assert parse_override("a.b = 1.5") == (["a", "b"], 1.5)
    assert parse_override("a=true") == (["a"], True)
    assert parse_override("a=[1, 2]") == (["a"], [1, 2])
    assert parse_override('a="x y"') == (["a"], "x y")
    assert parse_override("a=my-law") == (["a"], "my-law")  # a bare word is a string
    assert parse_override("a=inf")[1] == math.inf and math.isnan(parse_override("a=nan")[1])
    assert parse_override('a="b=c"') == (["a"], "b=c")  # the first = splits


@pytest.mark.parametrize(
    ("text", "key", "rule"),
    [
        ("noequals", "noequals", "expected KEY=VALUE with a dotted key path"),
        ("=1", "", "invalid key path (dotted names, e.g. robot.impedance.law)"),
        ("a..b=1", "a..b", "invalid key path (dotted names, e.g. robot.impedance.law)"),
        ("1a=2", "1a", "invalid key path (dotted names, e.g. robot.impedance.law)"),
        ("a=b c", "a", "value is not valid TOML: 'b c'"),
        ("a=b=c", "a", "value is not valid TOML: 'b=c'"),
        ("a=[1,", "a", "value is not valid TOML: '[1,'"),
    ],
)
def test_a_bad_override_names_itself(text, key, rule):
    _says(_error(parse_override, text, source="cli"), "cli", key, rule)


def test_overrides_as_a_mapping_keep_python_values_and_show_them_as_toml():
    value = [0.1, 0.2]
    pairs = override_pairs({"plan.targets": value, "seed": 3, "log.enabled": False,
                            "x.y": {"a": 1, "b": "s"}, "z": None, "t": (1, 2)})  # fmt: skip
    assert [p[2] for p in pairs] == [
        "plan.targets=[0.1, 0.2]", "seed=3", "log.enabled=false", 'x.y={ a = 1, b = "s" }',
        "z=None", "t=[1, 2]",
    ]  # fmt: skip
    assert pairs[0][0] == ["plan", "targets"] and pairs[0][1] == value
    value.append(9.0)
    assert pairs[0][1] == [0.1, 0.2]  # a copy
    assert override_pairs(None) == [] and override_pairs(["a=1"]) == [(["a"], 1, "a=1")]
    _says(
        _error(override_pairs, "a=1"),
        "--set",
        "a=1",
        "overrides are a list of KEY=VALUE or a mapping",
    )
    _says(
        _error(override_pairs, {"a-b.c": 1}, source="api"),
        "api",
        "a-b.c",
        "invalid key path (dotted names)",
    )


def test_applying_overrides_checks_each_key_against_the_schema():
    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    cases = [
        (["seed.x=1"], "seed", "is not a table in the scenario file"),
        (["robot.impedance=1"], "robot.impedance", "is a table; set one of its keys"),
        (["plan.movements.to_m=1"], "plan.movements", "lists of tables cannot be set with --set"),
        (["faults.kind=nan"], "faults", "lists of tables cannot be set with --set"),
    ]
    for ovr, key, rule in cases:
        _says(_error(apply_overrides, data, ovr), "--set", key, rule)
    _says(
        _error(apply_overrides, {"robot": 5}, ["robot.impedance.law=constant"]),
        "--set",
        "robot",
        "is not a table in the scenario file",
    )
    _says(
        _error(apply_overrides, {}, ["seed.x=1"]),
        "--set",
        "seed.x",
        "unknown key (not a table above it)",
    )
    err = _error(apply_overrides, data, ["sensor.nope=1"])
    assert err.key == "sensor.nope" and err.rule.startswith("unknown key (valid here: ")
    out = apply_overrides({}, ["robot.impedance.proposed.tau_s=0.1", "human.subject=s3"])
    assert out == {"robot": {"impedance": {"proposed": {"tau_s": 0.1}}}, "human": {"subject": "s3"}}
    before = copy.deepcopy(data)
    changed = apply_overrides(data, ["robot.impedance.proposed.tau_s=0.1"])
    assert changed["robot"]["impedance"]["proposed"]["tau_s"] == 0.1
    assert data == before  # the input is left alone


# --- files and the loaded scenario ----------------------------------------------------------


def test_reading_a_file_names_what_is_wrong_with_it(tmp_path):
    _says(_error(read_toml, tmp_path / "no.toml"), str(tmp_path / "no.toml"), "", "file not found")
    _says(_error(read_toml, tmp_path), str(tmp_path), "", "is a folder, not a scenario file")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    err = _error(read_toml, bad)
    assert err.source == str(bad) and err.key == "" and err.rule.startswith("invalid TOML: ")
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b'name = "\xff\xfe"\n')
    err = _error(read_toml, binary)
    assert err.rule == (
        "cannot read: 'utf-8' codec can't decode byte 0xff in position 8: invalid start byte"
    )


def test_a_seed_given_separately_is_an_integer_of_at_least_zero():
    for bad in (-1, True, 1.5, "3"):
        _says(_error(from_data, {"name": "x"}, seed=bad), "--seed", "seed",
              f"must be an integer >= 0, got {bad!r}")  # fmt: skip
    assert from_data({"name": "x"}, seed=0).scenario.seed == 0


def test_a_loaded_scenario_names_its_source_and_overrides(tmp_path):
    loaded = from_data({"name": "x"}, overrides=["seed=4", "duration_s=12"])
    assert isinstance(loaded, LoadedScenario) and loaded.path is None
    assert loaded.overrides == ("seed=4", "duration_s=12")
    assert loaded.source == "<python> (with --set)" and loaded.scenario.seed == 4
    assert loaded.to_toml().startswith(
        "# Resolved scenario (source: <python>; --set seed=4 duration_s=12)\n"
    )
    err = _error(from_data, {"name": "x"}, overrides=["duration_s=-1"])
    assert err.source == "<python> (with --set)"
    plain = from_data({"name": "x"})
    assert plain.source == "<python>" and plain.to_toml().startswith(
        '# Resolved scenario (source: <python>)\nname = "x"\n'
    )
    path = SCENARIOS / "exp2_proposed.toml"
    on_disk = load(path, overrides={"seed": 5}, seed=6)
    assert on_disk.path == path and on_disk.scenario.seed == 6
    assert on_disk.source == f"{path} (with --set)" and on_disk.overrides == ("seed=5",)
    assert as_loaded(on_disk) is on_disk and as_loaded(plain.scenario).scenario is plain.scenario
    with pytest.raises(TypeError, match=r"^expected a Scenario or LoadedScenario, got dict$"):
        as_loaded({"name": "x"})


# --- rules that only a plug-in law's parameters use ---------------------------------------


def _plugin_rule(monkeypatch, cls, params):
    """The message for a plug-in law ``test_rules`` given ``params`` in its sub-table."""
    _register(monkeypatch, "test_rules", cls)
    data = {"name": "x", "robot": {"impedance": {"law": "test_rules", "test_rules": params}}}
    return _error(validate, data)


def _odd(v: int) -> int:
    if v % 2 == 0:
        raise ValueError("must be odd")
    return v


class _Ruled:
    def __init__(
        self,
        below: Annotated[float, Field(lt=1.0)] = 0.5,
        step: Annotated[float, Field(multiple_of=0.5)] = 1.0,
        odd: Annotated[int, AfterValidator(_odd)] = 1,
    ) -> None: ...

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        return 20.0, 0.0


@pytest.mark.parametrize(
    ("params", "key", "rule"),
    [
        ({"below": 2.0}, "below", "must be < 1, got 2.0"),
        ({"odd": 4}, "odd", "must be odd"),
        ({"step": 0.7}, "step", "input should be a multiple of 0.5"),
    ],
)
def test_the_rules_of_plugin_parameters_have_their_own_words(monkeypatch, params, key, rule):
    err = _plugin_rule(monkeypatch, _Ruled, params)
    _says(err, "<scenario>", f"robot.impedance.test_rules.{key}", rule)


class _StateUnstable:
    """Stable at rest; a damping of 3000 N s/m (dt c/m = 3) in one corner of the state only."""

    def __init__(self, on: str = "v") -> None:
        self.on = on

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        import numpy as np

        value = {"x": x_m, "v": v_mps, "f": f_n}[self.on]
        c = np.where(np.abs(np.asarray(value, float)) >= {"x": 0.1, "v": 1.0, "f": 50.0}[self.on],
                     3000.0, 20.0)  # fmt: skip
        return c, np.zeros_like(c)


@pytest.mark.parametrize("on", ["x", "v", "f"])
def test_a_law_unstable_only_at_some_state_is_refused(monkeypatch, on):
    """The law is sampled over positions up to 0.1 m, velocities up to 1 m/s and forces up to
    50 N, each passed as itself: one that diverges only there is refused at validation."""

    class Law(_StateUnstable):
        def __init__(self, on: str = on) -> None:
            super().__init__(on)

    _register(monkeypatch, "test_state", Law)
    err = _error(validate, {"name": "x", "robot": {"impedance": {"law": "test_state"}}})
    assert err.key == "robot.impedance.test_state"
    assert "diverges with damping 3000 N s/m and stiffness 0 N/m at t = 0 s after onset" in err.rule
