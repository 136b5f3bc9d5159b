"""Scenario input that breaks a rule: the whole one-line message (file, key, rule) for each kind
of mistake, and the override and file-reading paths a user's typing goes through."""

import copy
import math
import re
from typing import Annotated

import numpy as np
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


# --- rules across fields: each one broken on its own, and the boundary it draws --------------

_FAULT = {"kind": "sensor_nan", "start_s": 1.0, "duration_s": 0.1}
_OFC_MSG = "needs robot.impedance.virtual_mass_kg > 0 (the mass the human expects)"
_CROSS = [
    # (bundled file, overrides, key, rule)
    ("exp2_proposed", {"duration_s": 10.4}, "duration_s",
     "must cover the plan and its last hold, which end at 10.5 s (got 10.4)"),
    ("exp2_proposed", {"duration_s": 9.5}, "duration_s",  # the last movement's end, not its hold
     "must cover the plan and its last hold, which end at 10.5 s (got 9.5)"),
    ("exp2_proposed", {"plan.perturbation.kind": "multisine"}, "plan.perturbation.kind",
     "needs plan.leader = 'robot'"),
    ("exp1_follower_perturbed", {"plan.perturbation.band_hz": [5.0, 5.0]},
     "plan.perturbation.band_hz", "must be [low, high], low < high"),
    ("exp2_proposed", {"safety.soft_limits_m": [0.2, 0.2]}, "safety.soft_limits_m",
     "must be [low, high], low < high"),
    ("exp2_proposed", {"safety.soft_limits_m": [0.1, 0.3]}, "plan.start_m",
     "must lie within safety.soft_limits_m [0.1, 0.3]"),
    ("exp2_proposed", {"safety.soft_limits_m": [-0.3, -0.1]}, "plan.start_m",
     "must lie within safety.soft_limits_m [-0.3, -0.1]"),
    ("exp2_proposed", {"safety.tank.initial_energy_j": 1.5}, "safety.tank.initial_energy_j",
     "must be <= safety.tank.capacity_j (1 J)"),
    ("exp2_proposed", {"faults": [_FAULT, {**_FAULT, "start_s": 14.0}]}, "faults[1].start_s",
     "must be before the run's end (14 s)"),
    ("exp2_proposed", {"faults": [_FAULT, {**_FAULT, "magnitude": 2.0}]}, "faults[1].magnitude",
     "is unused by sensor_nan: leave it out"),
    ("exp2_ofc", {"human.leader.control_period_s": 0.0015}, "human.leader.control_period_s",
     "must be a whole multiple of robot.control_period_s (0.001 s)"),
    ("exp2_ofc", {"human.leader.control_period_s": 0.0004, "human.leader.delay_s": 0.0},
     "human.leader.control_period_s",
     "must be a whole multiple of robot.control_period_s (0.001 s)"),
    ("exp2_ofc", {"human.leader.delay_s": 0.055}, "human.leader.delay_s",
     "must be a whole number of control periods (0.01 s)"),
    ("exp2_ofc", {"plan.leader": "robot"}, "human.leader.model", "ofc needs plan.leader = 'human'"),
    ("exp2_ofc", {"robot.present": False}, "human.leader.partner_model",
     "needs a robot (robot.present = true)"),
    ("exp2_ofc", {"robot.impedance.virtual_mass_kg": 0.0}, "human.leader.partner_model", _OFC_MSG),
    ("exp2_ofc", {"human.arm.activation_tau_s": 0.0}, "human.arm.activation_tau_s",
     "must be > 0 for the ofc leader"),
    ("exp2_ofc", {"human.feedforward.model": "human_like"}, "human.feedforward.model",
     "applies to the equilibrium_point leader; the ofc leader has human.leader.partner_model"),
    ("exp2_human_alone", {"plan.leader": "robot"}, "robot.present",
     "false needs plan.leader = 'human'"),
    ("exp2_proposed", {"robot.servo.latency_s": 0.0015}, "robot.servo.latency_s",
     "must be a whole number of control periods (0.001 s)"),
    ("exp2_proposed", {"sensor.delay_s": 0.0005}, "sensor.delay_s",
     "must be a whole number of control periods (0.001 s)"),
    # repeated trials and adaptation
    ("exp1_follower", {"human.leader.trials": 2}, "human.leader.trials",
     "needs plan.leader = 'human'"),
    ("exp2_proposed", {"human.leader.trials": 2, "plan.start_m": 0.05}, "human.leader.trials",
     "needs a plan that ends where it starts (plan.start_m = 0.05, last to_m = 0)"),
    ("exp1_follower", {"human.partner.model": "follower"}, "human.partner.model",
     "needs plan.leader = 'human'"),
    ("exp2_human_pair", {"robot.present": False}, "human.partner.model",
     "needs robot.present = true (the motor renders the partner's hand)"),
    ("exp2_ofc", {"human.partner.model": "follower", "human.leader.partner_model": "actual_law"},
     "human.leader.partner_model",
     "actual_law has no law to model with a human partner (use none or human_like)"),
    ("exp2_human_pair", {"human.feedforward.model": "robot_law"}, "human.feedforward.model",
     "robot_law has no law to model with a human partner (use human_like)"),
    ("exp2_proposed", {"human.leader.cost_of_time.weight": 1.0}, "human.leader.cost_of_time.weight",
     "applies to the ofc leader (the equilibrium-point leader follows its plan)"),
    ("exp2_proposed", {"scene.object_added_mass_by_trial_kg": [0.0, 1.0]},
     "scene.object_added_mass_by_trial_kg",
     "needs one value per trial (human.leader.trials = 1), got 2"),
    ("exp2_load_adaptation", {"human.leader.adaptation.model": "feedback_error",
                              "human.leader.model": "ofc"},
     "human.leader.adaptation.model", "feedback_error applies to the equilibrium_point leader"),
    ("exp2_load_adaptation", {"human.leader.adaptation.model": "load_model",
                              "human.leader.model": "equilibrium_point"},
     "human.leader.adaptation.model", "load_model applies to the ofc leader"),
    ("exp2_load_adaptation", {"human.leader.trials": 1,
                              "scene.object_added_mass_by_trial_kg": [0.0]},
     "human.leader.adaptation.model", "needs human.leader.trials >= 2"),
]  # fmt: skip


def _cross(file: str, overrides: dict) -> dict:
    from coopcarry.scenario import apply_overrides

    return apply_overrides(read_toml(SCENARIOS / f"{file}.toml"), overrides)


@pytest.mark.parametrize(("file", "overrides", "key", "rule"), _CROSS)
def test_each_rule_across_fields_names_its_key(file, overrides, key, rule):
    _says(_error(validate, _cross(file, overrides), source="s.toml"), "s.toml", key, rule)


@pytest.mark.parametrize("setup", [
    {"plan.leader": "robot", "robot.present": True},
    {"robot.present": False},
    {"human.partner.model": "follower"},
], ids=["robot-leads", "no-robot", "human-partner"])  # fmt: skip
def test_faults_need_the_robot_following_the_human(setup):
    base = "exp2_human_pair" if "human.partner.model" in setup else "exp2_proposed"
    data = _cross(base, {**setup, "faults": [_FAULT]})
    _says(
        _error(validate, data, source="s.toml"), "s.toml", "faults[0].kind",
        "faults need the robot following the human (plan.leader = 'human', robot.present = "
        "true, human.partner.model = 'none')",
    )  # fmt: skip


@pytest.mark.parametrize(
    "kind", ["sensor_spike", "sensor_bias_step", "sensor_drift", "human_shove"]
)
def test_faults_with_a_magnitude_need_one_and_the_others_refuse_one(kind):
    data = _cross("exp2_proposed", {"faults": [{**_FAULT, "kind": kind}]})
    _says(
        _error(validate, data, source="s.toml"), "s.toml", "faults[0].magnitude",
        f"must be non-zero for {kind}",
    )  # fmt: skip
    validate(_cross("exp2_proposed", {"faults": [{**_FAULT, "kind": kind, "magnitude": -3.0}]}))
    for other in ("sensor_dropout", "sensor_stuck", "grip_loss"):
        data = _cross("exp2_proposed", {"faults": [{**_FAULT, "kind": other, "magnitude": 1.0}]})
        assert _error(validate, data).rule == f"is unused by {other}: leave it out"


@pytest.mark.parametrize(("file", "overrides"), [
    ("exp2_proposed", {"duration_s": 10.5}),  # the last hold ends exactly at the run's end
    ("exp2_proposed", {"safety.soft_limits_m": [0.0, 0.3]}),  # the start on a soft limit
    ("exp2_proposed", {"safety.soft_limits_m": [-0.3, 0.0]}),
    ("exp2_proposed", {"safety.tank.initial_energy_j": 1.0}),  # a full tank
    ("exp2_proposed", {"faults": [{**_FAULT, "start_s": 13.999}]}),
    ("exp1_follower_perturbed", {"plan.perturbation.band_hz": [5.0, 5.01]}),
    ("exp2_ofc", {"human.leader.control_period_s": 0.001, "human.leader.delay_s": 0.05}),
    ("exp2_ofc", {"human.leader.control_period_s": 0.003, "human.leader.delay_s": 0.051}),
    ("exp2_ofc", {"human.leader.partner_model": "none", "robot.present": False}),
    ("exp2_ofc", {"human.leader.partner_model": "none", "robot.impedance.virtual_mass_kg": 0.0}),
    ("exp2_proposed", {"robot.servo.latency_s": 0.003, "sensor.delay_s": 0.002}),
    ("exp2_proposed", {"human.leader.trials": 2}),
    ("exp2_proposed", {"scene.object_added_mass_by_trial_kg": [1.0]}),
    ("exp2_human_pair", {"human.feedforward.model": "human_like"}),
])  # fmt: skip
def test_the_boundaries_of_the_rules_across_fields_are_valid(file, overrides):
    validate(_cross(file, overrides), source="s.toml")


class _OneSided:
    """Stable (20 N s/m) except where ``pred(t, x, v, f)`` holds: 3000 N s/m (dt c/m = 3)."""

    pred = staticmethod(lambda t, x, v, f: np.zeros_like(t, dtype=bool))

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        c = np.where(self.pred(*(np.asarray(a, float) for a in (t_s, x_m, v_mps, f_n))),
                     3000.0, 20.0)  # fmt: skip
        return c, np.zeros_like(c)


@pytest.mark.parametrize(
    ("corner", "pred"),
    [
        ("x <= -0.1 m", lambda t, x, v, f: x <= -0.1 + 1e-12),
        ("x >= 0.1 m", lambda t, x, v, f: x >= 0.1 - 1e-12),
        ("v <= -1 m/s", lambda t, x, v, f: v <= -1.0 + 1e-12),
        ("v >= 1 m/s", lambda t, x, v, f: v >= 1.0 - 1e-12),
        ("f <= -50 N", lambda t, x, v, f: f <= -50.0 + 1e-9),
        ("f >= 50 N", lambda t, x, v, f: f >= 50.0 - 1e-9),
        ("at rest, x = v = f = 0", lambda t, x, v, f: (x == 0) & (v == 0) & (f == 0) & (t > 1)),
        ("at the run's end", lambda t, x, v, f: t >= 14.0 - 1e-9),
    ],
)
def test_each_extreme_of_the_sampled_states_is_sampled(monkeypatch, corner, pred):
    """The validation samples the law at both signs of each extreme (docstring of the check):
    a law that diverges only on one side of one of them is refused."""

    class Law(_OneSided):
        pass

    Law.pred = staticmethod(pred)
    _register(monkeypatch, "test_corner", Law)
    err = _error(validate, {"name": "x", "robot": {"impedance": {"law": "test_corner"}}})
    assert "diverges with damping 3000 N s/m and stiffness 0 N/m" in err.rule, corner


def test_a_law_of_constants_is_sampled_at_every_state(monkeypatch):
    """A law may return plain numbers for arrays: they stand for every sampled state."""

    class Constant:
        def __init__(self, c: float = 20.0, k: float = 0.0) -> None:
            self.c, self.k = c, k

        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            return self.c, self.k

    _register(monkeypatch, "test_const", Constant)
    imp = {"law": "test_const", "test_const": {"c": 3000.0}}
    err = _error(validate, {"name": "x", "robot": {"impedance": imp}})
    assert "diverges with damping 3000 N s/m and stiffness 0 N/m at t = 0 s after onset" in (
        err.rule
    )
    # The stiffness limit is dt sqrt(k/m) < 2.828: 5e6 N/m is stable at 1 kg and 1 ms, twice
    # that is not (each pair is evaluated as given, damping and stiffness in their places).
    for k, ok in ((5e6, True), (1e7, False), (0.0, True)):
        imp = {"law": "test_const", "test_const": {"c": 0.0, "k": k}}
        data = {"name": "x", "robot": {"impedance": imp}}
        if ok:
            validate(data)
        else:
            assert "stiffness 1e+07 N/m" in _error(validate, data).rule


def test_without_mass_the_damping_must_stay_positive_where_the_law_is_evaluated(monkeypatch):
    class Law:
        def __init__(self, c: float = 2.0, nan_after_s: float = 5.0) -> None:
            self.c, self.nan_after_s = c, nan_after_s

        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            t = np.asarray(t_s, float)
            return np.where(t > self.nan_after_s, np.nan, self.c), np.full_like(t, 10.0)

    _register(monkeypatch, "test_nan", Law)
    massless = {"virtual_mass_kg": 0.0, "rest": {"damping_nspm": 20.0, "stiffness_npm": 0.0}}
    # A NaN damping is not > 0: named at the first time it appears (215 x 14 s / 600 = 5.02 s).
    data = {"name": "x", "robot": {"impedance": {**massless, "law": "test_nan"}}}
    _says(
        _error(validate, data), "<scenario>", "robot.impedance.test_nan",
        "damping must stay > 0 when virtual_mass_kg = 0 (it is nan N s/m at t = 5.02 s after "
        "onset)",
    )  # fmt: skip
    # A small positive damping without mass is fine (dt k/c = 0.02 here), and with a mass a
    # damping of zero is too: the rule is for the massless admittance only.
    validate({"name": "x", "robot": {"impedance": {
        **massless, "law": "test_nan", "test_nan": {"c": 0.5, "nan_after_s": 100.0}}}})  # fmt: skip
    validate({"name": "x", "robot": {"impedance": {
        "law": "test_nan", "test_nan": {"c": 0.0, "nan_after_s": 100.0}}}})  # fmt: skip


def test_a_value_that_must_be_a_table_says_so():
    _says(_error(validate, {"name": "x", "robot": 3}), "<scenario>", "robot",
          "must be a table, got 3")  # fmt: skip
    _says(_error(validate, {"name": "x", "robot": {"impedance": "stiff"}}, source="a.toml"),
          "a.toml", "robot.impedance", "must be a table, got 'stiff'")  # fmt: skip


def test_a_file_that_is_not_utf8_cannot_be_read(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "Müller"\n'.encode("latin-1"))
    err = _error(read_toml, p)
    assert (err.source, err.key) == (str(p), "")
    assert err.rule.startswith("cannot read: 'utf-8' codec can't decode byte 0xfc")


def test_override_values_are_toml_and_bare_words_strings():
    assert parse_override("a=true") == (["a"], True)
    assert parse_override("a=false") == (["a"], False)
    assert parse_override("a=inf") == (["a"], math.inf)
    parts, nan = parse_override("a=nan")
    assert parts == ["a"] and math.isnan(nan)
    assert parse_override("a=word") == (["a"], "word")
    assert parse_override("Robot.Law_2=1") == (["Robot", "Law_2"], 1)  # any case, digits
    err = _error(parse_override, "a-b=1")
    assert err.source == "--set"  # the default source of a --set string
    err = _error(override_pairs, ["a-b=1"], source="api")
    assert err.source == "api"  # ... and the caller's, through a list of them
    assert _error(override_pairs, ["a-b=1"]).source == "--set"


def test_an_override_mapping_copies_nested_values_and_writes_toml_with_equals_signs():
    inner = [1.0, 2.0]
    value = [inner, [3.0]]
    pairs = override_pairs({"plan.targets": value, "name": "a=b", "Upper.Key": 1})
    inner.append(9.0)
    assert pairs[0][1] == [[1.0, 2.0], [3.0]]  # a deep copy
    assert pairs[1][2] == 'name="a=b"'
    assert pairs[2][0] == ["Upper", "Key"]


def test_a_plug_in_law_that_failed_to_load_is_named_where_it_is_used(monkeypatch):
    from coopcarry import scenario

    monkeypatch.setattr(
        scenario, "broken_law", lambda n: "ImportError: no module x" if n == "bad" else None
    )
    rule = "plug-in law installed but failed to load (ImportError: no module x)"
    for imp, key in (({"law": "bad"}, "law"), ({"bad": {"a": 1}}, "bad")):
        err = _error(validate, {"name": "x", "robot": {"impedance": imp}}, source="s.toml")
        _says(err, "s.toml", f"robot.impedance.{key}", rule)


def test_validation_leaves_its_input_alone():
    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    before = copy.deepcopy(data)
    validate(data)
    assert data == before


def test_the_admittance_is_checked_only_where_the_robot_follows_the_human():
    """Only a follower admittance is integrated: a robot-led run, a run without a robot and a
    run between two humans accept an impedance the follower's RK4 could not integrate."""
    unstable = {"robot.impedance.rest.damping_nspm": 3000.0}
    for file in ("exp1_follower", "exp2_human_alone", "exp2_human_pair"):
        validate(_cross(file, unstable))
    assert _error(validate, _cross("exp2_proposed", unstable)).key == "robot.impedance.rest"


def test_more_rules_across_fields():
    _says(_error(validate, _cross("exp2_proposed", {
        "robot.impedance.virtual_mass_kg": 0.0, "robot.impedance.proposed.c_inf_nspm": 0.0}),
        source="s.toml"), "s.toml", "robot.impedance.proposed",
        "damping must stay > 0 when virtual_mass_kg = 0")  # fmt: skip
    data = _cross(
        "exp2_ofc", {"human.leader.trials": 2, "human.leader.adaptation.model": "load_model"}
    )
    _says(_error(validate, data, source="s.toml"), "s.toml", "human.leader.adaptation.model",
          "load_model needs human.leader.partner_model = 'none' (it learns the whole load; a "
          "partner schedule on top would count the partner twice)")  # fmt: skip
    # The ofc leader may model its partner's actual law when the partner is the robot.
    validate(_cross("exp2_ofc", {"human.leader.partner_model": "actual_law"}))
    # An unknown key of an override names --set as its source.
    err = _error(apply_overrides, read_toml(SCENARIOS / "exp2_proposed.toml"), ["plan.nope=1"])
    assert (err.source, err.key) == ("--set", "plan.nope")
