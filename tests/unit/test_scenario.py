"""Strict scenario schema: bundled files validate; bad input names file, key and rule."""

import math
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel

from coopcarry.errors import ScenarioError
from coopcarry.scenario import (
    Scenario,
    apply_overrides,
    from_data,
    load,
    parse_override,
    read_toml,
    scenario_hash,
    to_toml,
    validate,
)
from coopcarry.scenario_docs import END, key_table

from ..conftest import ROOT, SCENARIOS

BUNDLED = sorted(SCENARIOS.glob("*.toml"))


def test_bundled_set_is_complete():
    names = [p.stem for p in BUNDLED]
    for law in ("proposed", "constant", "arbitrary"):
        assert any(law in n for n in names)
    assert any(read_toml(p)["plan"]["leader"] == "robot" for p in BUNDLED)


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scenarios_validate(path):
    sc = load(path).scenario
    assert sc.name == path.stem
    with pytest.raises(Exception, match="frozen"):
        sc.seed = 3  # typed, frozen objects


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
@pytest.mark.parametrize("law", ["constant", "proposed", "arbitrary"])
def test_switching_the_law_gives_a_valid_scenario(path, law):
    sc = load(path, overrides=[f'robot.impedance.law="{law}"']).scenario
    assert sc.robot.impedance.law == law


def test_a_minimal_file_is_the_default_scenario(tmp_path):
    """Schema defaults equal the bundled default, so `name` alone gives exp2_proposed."""
    default = load(SCENARIOS / "exp2_proposed.toml").scenario
    p = tmp_path / "mini.toml"
    p.write_text(f'name = "exp2_proposed"\ndescription = "{default.description}"\n')
    mini = load(p).scenario
    assert mini == default
    assert scenario_hash(mini) == scenario_hash(default)


def test_the_resolved_toml_round_trips(tmp_path):
    for path in BUNDLED:
        sc = load(path).scenario
        p = tmp_path / f"{path.stem}.toml"
        p.write_text(to_toml(sc))
        assert load(p).scenario == sc


MINIMAL = """
name = "t"
seed = 0
duration_s = 3.5
[plan]
leader = "human"
movements = [{ to_m = 0.1, duration_s = 1.0 }]
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_minimal_scenario_gets_defaults(tmp_path):
    sc = load(_write(tmp_path, MINIMAL)).scenario
    assert sc.robot.impedance.rest.damping_nspm == 100.0
    assert sc.robot.impedance.laws["constant"].damping_nspm == 16.0
    assert sc.plan.movements[0].hold_s == 1.5


@pytest.mark.parametrize(
    ("edit", "key", "rule"),
    [
        ("\n[robot]\nspeed = 1", "robot.speed", "unknown key (valid here: control_period_s, end,"),
        ('\n[sensor]\nforce_noise_n = "a lot"', "sensor.force_noise_n", "must be a number"),
        ("\n[sensor]\nforce_noise_n = nan", "sensor.force_noise_n", "must be finite"),
        ("\n[sensor]\nforce_noise_n = -1.0", "sensor.force_noise_n", "must be >= 0"),
        ("\n[sensor]\nforce_noise_n = 101.0", "sensor.force_noise_n", "must be <= 100"),
        ('\n[robot.impedance]\nlaw = "spring"', "robot.impedance.law", "must be one of"),
        ("\n[robot.impedance.sprung]\nc = 1", "robot.impedance.sprung", "unknown key"),
        ("\n[robot.impedance.proposed]\nc0 = 1", "robot.impedance.proposed.c0", "unknown key"),
        ("\n[scene]\nobject_mass_kg = true", "scene.object_mass_kg", "must be a number"),
        ("seed = 1.5", "seed", "must be an integer, got 1.5"),
        (
            "\n[robot.impedance.proposed]\ndamping_nspm = [1.0, nan]",
            "robot.impedance.proposed.damping_nspm[1]",
            "must be finite",
        ),
        (
            "\n[robot.impedance.arbitrary]\ntime_s = [0.0, inf]",
            "robot.impedance.arbitrary.time_s[1]",
            "must be finite",
        ),
    ],
)
def test_bad_values_are_rejected_with_file_key_rule(tmp_path, edit, key, rule):
    text = MINIMAL.replace("seed = 0", edit) if edit.startswith("seed") else MINIMAL + edit
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: {key}: ") and rule in msg, msg
    assert "\n" not in msg


def test_nan_inside_the_perturbation_band_is_rejected():
    data = {"name": "x", "plan": {"leader": "robot", "perturbation": {"band_hz": [2.0, math.nan]}}}
    with pytest.raises(ScenarioError, match=r"plan\.perturbation\.band_hz\[1\]: must be finite"):
        validate(data)


# ---- every bound of every key, at the bound and just beyond it -----------------------------


def _bounded_keys():
    """(dotted key, bound kind, bound value) of every numeric key of the schema."""

    def walk(model: type[BaseModel], prefix: list[str]):
        for name, info in model.model_fields.items():
            if info.exclude:
                continue
            ann = info.annotation
            subs = [a for a in (ann, *typing.get_args(ann)) if isinstance(a, type)]
            sub = next((a for a in subs if issubclass(a, BaseModel)), None)
            if sub is not None and typing.get_origin(ann) is not list:
                yield from walk(sub, [*prefix, name])
                continue
            for meta in info.metadata:
                for kind in ("ge", "gt", "le", "lt"):
                    value = getattr(meta, kind, None)
                    if value is not None:
                        yield ".".join([*prefix, name]), kind, value, ann

    from coopcarry.impedance import law_entry

    yield from walk(Scenario, [])
    for law in ("constant", "proposed"):
        yield from walk(law_entry(law).params, ["robot", "impedance", law])


BOUNDS = [b for b in _bounded_keys() if not b[0].startswith("plan.movements")]


def _with(key: str, value):
    data = {"name": "x", "duration_s": 600.0}
    node = data
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return data


@pytest.mark.parametrize(("key", "kind", "bound", "ann"), BOUNDS, ids=lambda b: str(b))
def test_every_range_is_enforced_at_its_bound(key, kind, bound, ann):
    is_int = ann is int
    step = 1 if is_int else max(abs(bound) * 1e-9, 1e-12)
    outside = bound - step if kind in ("ge", "gt") else bound + step
    data = _with(key, outside)
    with pytest.raises(ScenarioError) as info:
        validate(data)
    assert key in str(info.value)
    at = _with(key, int(bound) if is_int else float(bound))
    if kind in ("ge", "le"):
        try:
            validate(at)
        except ScenarioError as exc:  # a cross-field rule may still object, not the range
            assert key not in str(exc) or "must cover" in str(exc), exc
    else:
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            validate(at)


def test_known_bounds_hold():
    """A few bounds stated independently of the schema: if one is dropped, this fails."""
    for key, bad in (
        ("duration_s", 600.5),
        ("sensor.force_noise_n", 100.5),
        ("human.arm.hand_mass_kg", 10.5),
        ("scene.object_mass_kg", 51.0),
        ("robot.impedance.virtual_mass_kg", 101.0),
        ("plan.start_m", 0.31),
        ("plan.start_m", -0.31),
        ("robot.impedance.proposed.tau_s", 0.0),
        ("robot.impedance.rest.damping_nspm", 0.0),
    ):
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            validate(_with(key, bad))
    with pytest.raises(ScenarioError, match=r"plan\.movements\[0\]\.to_m: must be <= 0\.35"):
        validate({"name": "x", "plan": {"movements": [{"to_m": 0.36, "duration_s": 1.0}]}})


def test_missing_required_and_plan_longer_than_run(tmp_path):
    with pytest.raises(ScenarioError, match="name: is required"):
        load(_write(tmp_path, MINIMAL.replace('name = "t"', "")))
    with pytest.raises(ScenarioError, match="duration_s: must cover the plan"):
        load(_write(tmp_path, MINIMAL.replace("duration_s = 3.5", "duration_s = 3.4")))


def test_table_schedule_rules(tmp_path):
    bad = MINIMAL + '\n[robot.impedance.proposed]\nshape = "table"\ntime_s = [0.0, 0.1]\n'
    bad += "damping_nspm = [100.0]\nstiffness_npm = [0.0, 0.0]\n"
    with pytest.raises(ScenarioError, match=r"robot\.impedance\.proposed: .*same length"):
        load(_write(tmp_path, bad))


def test_zero_virtual_mass_needs_damping():
    data = {"name": "x", "robot": {"impedance": {"law": "proposed", "virtual_mass_kg": 0.0,
                                                 "proposed": {"c_inf_nspm": 0.0}}}}  # fmt: skip
    with pytest.raises(ScenarioError, match="damping must stay > 0"):
        validate(data)


def test_override_parsing():
    assert parse_override('robot.impedance.law="constant"') == (
        ["robot", "impedance", "law"],
        "constant",
    )
    assert parse_override("robot.impedance.law=constant")[1] == "constant"  # bare word
    assert parse_override("sensor.force_noise_n=0.1")[1] == 0.1
    assert parse_override("plan.start_s=2")[1] == 2
    with pytest.raises(ScenarioError, match="not valid TOML"):
        parse_override("sensor.force_noise_n=[1,")
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_override("sensor.force_noise_n")


def test_override_unknown_key_lists_the_valid_names():
    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    with pytest.raises(
        ScenarioError, match=r"robot\.impedanse: unknown key \(valid here: control_period_s, end"
    ):
        apply_overrides(data, ["robot.impedanse.law=constant"])
    with pytest.raises(ScenarioError, match=r"valid here: .*arbitrary.*constant.*law.*proposed"):
        apply_overrides(data, ["robot.impedance.sprung.c=1"])
    with pytest.raises(ScenarioError, match="is a table"):
        apply_overrides(data, ["robot.impedance=1"])
    with pytest.raises(ScenarioError, match="lists of tables"):
        apply_overrides(data, ["plan.movements.to_m=1"])
    out = apply_overrides(data, ["robot.impedance.constant.damping_nspm=20"])
    assert validate(out).robot.impedance.laws["constant"].damping_nspm == 20.0
    assert data["robot"]["impedance"]["constant"]["damping_nspm"] == 16.0  # input untouched


def test_seed_override_is_checked():
    with pytest.raises(ScenarioError, match="seed: must be an integer >= 0"):
        from_data({"name": "x"}, seed=-1)
    assert from_data({"name": "x"}, seed=7).scenario.seed == 7


def test_invalid_toml_is_one_line(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load(_write(tmp_path, "name = \n"))
    assert "invalid TOML" in str(info.value) and "\n" not in str(info.value)


def test_readme_key_table_is_the_schema():
    """scenarios/README.md's key table is generated from the schema: they never drift."""
    readme = (ROOT / "scenarios" / "README.md").read_text()
    assert END in readme
    assert key_table() in readme, (
        "scenarios/README.md is out of date: python -m coopcarry.scenario_docs --write "
        "scenarios/README.md"
    )
    for key in ("`robot.impedance.proposed.tau_s`", "`sensor.force_noise_n`", "`log.chunk_steps`"):
        assert key in readme


def test_a_perturbation_band_must_be_increasing():
    with pytest.raises(ScenarioError, match=r"plan\.perturbation\.band_hz: must be \[low, high\]"):
        load(
            SCENARIOS / "exp1_follower_perturbed.toml",
            overrides=["plan.perturbation.band_hz=[12, 3]"],
        )


def test_trial_and_adaptation_rules():
    """Repeated trials need a plan that returns to its start; one added mass per trial; the
    learner belongs to the equilibrium-point leader and needs trials to learn between."""
    ok = {"name": "x", "human": {"leader": {"trials": 2}},
          "scene": {"object_added_mass_by_trial_kg": [0.0, 3.0]}}  # fmt: skip
    assert validate(ok).human.leader.trials == 2
    cases = [
        ({"human.leader.trials": 2, "plan.movements": [{"to_m": 0.1, "duration_s": 1.0}]},
         r"human\.leader\.trials: needs a plan that ends where it starts"),
        ({"human.leader.trials": 3, "scene.object_added_mass_by_trial_kg": [0.0, 3.0]},
         r"scene\.object_added_mass_by_trial_kg: needs one value per trial"),
        ({"scene.object_added_mass_by_trial_kg": [1.0]}, None),
        ({"human.leader.trials": 2, "human.leader.adaptation.model": "feedback_error",
          "human.leader.model": "ofc"}, r"human\.leader\.adaptation\.model: feedback_error "
         r"applies to the equilibrium_point leader"),
        ({"human.leader.trials": 2, "human.leader.adaptation.model": "load_model"},
         r"human\.leader\.adaptation\.model: load_model applies to the ofc leader"),
        ({"human.leader.trials": 2, "human.leader.adaptation.model": "load_model",
          "human.leader.model": "ofc", "human.leader.partner_model": "human_like"},
         r"human\.leader\.adaptation\.model: load_model needs human\.leader\.partner_model"),
        ({"human.leader.adaptation.model": "feedback_error"},
         r"human\.leader\.adaptation\.model: needs human\.leader\.trials >= 2"),
        ({"human.leader.trials": 2, "plan.leader": "robot"},
         r"human\.leader\.trials: needs plan\.leader = 'human'"),
        ({"scene.object_added_mass_by_trial_kg": [float("nan")]},
         r"scene\.object_added_mass_by_trial_kg\[0\]"),
        ({"scene.object_added_mass_by_trial_kg": [-1.0]},
         r"scene\.object_added_mass_by_trial_kg\[0\]: must be >= 0"),
        ({"human.leader.cost_of_time.weight": 10.0},
         r"human\.leader\.cost_of_time\.weight: applies to the ofc leader"),
        ({"human.leader.cost_of_time.weight": 10.0, "human.leader.model": "ofc"}, None),
    ]  # fmt: skip
    for over, msg in cases:
        data: dict = {"name": "x"}
        for key, value in over.items():
            node = data
            *path, last = key.split(".")
            for part in path:
                node = node.setdefault(part, {})
            node[last] = value
        if msg is None:
            validate(data)
            continue
        with pytest.raises(ScenarioError, match=msg):
            validate(data)


def test_servo_latency_is_whole_control_periods():
    assert validate({"name": "x", "robot": {"servo": {"latency_s": 0.003}}}).robot.servo
    with pytest.raises(ScenarioError, match=r"robot\.servo\.latency_s: must be a whole number"):
        validate({"name": "x", "robot": {"servo": {"latency_s": 0.0025}}})


@pytest.mark.parametrize("law", ["{path}", "evil:Law", "evil.Law", "{stem}"])
def test_a_law_named_by_a_path_or_module_is_not_imported(tmp_path, monkeypatch, law):
    """Scenario files are data: a law comes from the registry (built-ins, installed entry points,
    in-process registration), never from a file or module a scenario names."""
    evil = tmp_path / "evil.py"
    marker = tmp_path / "imported"
    evil.write_text(f"open({str(marker)!r}, 'w').write('x')\nclass Law: ...\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = law.format(path=evil, stem=evil.stem)
    with pytest.raises(ScenarioError, match=r"robot\.impedance\.law: .*must be one of"):
        validate({"name": "x", "robot": {"impedance": {"law": name}}})
    assert not marker.exists()


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("safety.damping_range_nspm=[600.0, 500.0]", "safety.damping_range_nspm"),
        ("safety.stiffness_range_npm=[10.0, 1.0]", "safety.stiffness_range_npm"),
    ],
)
def test_impedance_bounds_must_be_low_then_high(override, key):
    with pytest.raises(ScenarioError, match=f"{key}: must be \\[low, high\\], low <= high"):
        load(SCENARIOS / "exp2_proposed.toml", overrides=[override])
    # Equal ends are a fixed value, not an error.
    load(SCENARIOS / "exp2_proposed.toml", overrides=["safety.damping_range_nspm=[50.0, 50.0]"])


def test_the_seeds_of_one_scenario_are_validated_once_each_as_a_fresh_validation(monkeypatch):
    """A sweep loads one scenario with many seeds; its rules run once, and every seed's scenario
    is the one a fresh validation gives (same fields, same hash), while other data, a changed
    value or a broken one, are validated on their own."""
    import coopcarry.scenario as scen

    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    calls = []
    real = scen.validate
    monkeypatch.setattr(scen, "_VALIDATED", {})
    monkeypatch.setattr(scen, "validate", lambda raw, **kw: calls.append(1) or real(raw, **kw))
    loaded = [scen.from_data(data, seed=s) for s in (1, 7, 2**63 - 1)]
    assert len(calls) == 1
    for ld, s in zip(loaded, (1, 7, 2**63 - 1), strict=True):
        fresh = real({**data, "seed": s}, source="<python>")
        assert ld.scenario.seed == s and ld.scenario == fresh
        assert ld.sha256 == scen.scenario_hash(fresh) and ld.to_toml().endswith(to_toml(fresh))
    other = scen.from_data(data, overrides=["robot.impedance.virtual_mass_kg=2.5"], seed=3)
    assert len(calls) == 2 and other.scenario.robot.impedance.virtual_mass_kg == 2.5
    with pytest.raises(ScenarioError, match="seed"):  # past the largest seed: refused as ever
        scen.from_data(data, seed=2**63)
    bad = {**data, "duration_s": -1.0}
    for _ in range(2):  # a broken scenario is refused every time, never remembered
        with pytest.raises(ScenarioError, match="duration_s"):
            scen.from_data(bad, seed=4)
