"""Strict scenario schema: bundled files validate; bad input names file, key and rule."""

from pathlib import Path

import pytest

from coopcarry.errors import ScenarioError
from coopcarry.scenario import apply_overrides, load, parse_override, read_toml, validate

from ..conftest import SCENARIOS

BUNDLED = sorted(SCENARIOS.glob("*.toml"))


def test_bundled_set_is_complete():
    names = [p.stem for p in BUNDLED]
    for law in ("proposed", "constant", "arbitrary"):
        assert any(law in n for n in names)
    assert any(read_toml(p)["plan"]["leader"] == "robot" for p in BUNDLED)


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scenarios_validate(path):
    sc = load(path).scenario
    assert sc["name"] == path.stem


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
@pytest.mark.parametrize("law", ["constant", "proposed", "arbitrary"])
def test_switching_the_law_gives_a_valid_scenario(path, law):
    sc = load(path, overrides=[f'robot.impedance.law="{law}"']).scenario
    assert sc["robot"]["impedance"]["law"] == law


MINIMAL = """
name = "t"
seed = 0
duration_s = 3.0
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
    assert sc["robot"]["impedance"]["rest"]["damping_nspm"] == 100.0
    assert sc["robot"]["impedance"]["constant"]["damping_nspm"] == 16.0
    assert sc["plan"]["movements"][0]["hold_s"] == 1.5


@pytest.mark.parametrize(
    ("edit", "key", "rule"),
    [
        ("\n[robot]\nspeed = 1", "robot.speed", "unknown key"),
        ('\n[sensor]\nforce_noise_n = "a lot"', "sensor.force_noise_n", "must be a number"),
        ("\n[sensor]\nforce_noise_n = nan", "sensor.force_noise_n", "must be finite"),
        ("\n[sensor]\nforce_noise_n = -1.0", "sensor.force_noise_n", "must be >= 0"),
        ('\n[robot.impedance]\nlaw = "spring"', "robot.impedance.law", "must be one of"),
        ("\n[scene]\nobject_mass_kg = true", "scene.object_mass_kg", "must be a number"),
    ],
)
def test_bad_values_are_rejected_with_file_key_rule(tmp_path, edit, key, rule):
    p = _write(tmp_path, MINIMAL + edit)
    with pytest.raises(ScenarioError) as info:
        load(p)
    msg = str(info.value)
    assert str(p) in msg and key in msg and rule in msg
    assert "\n" not in msg


def test_missing_required_and_plan_longer_than_run(tmp_path):
    with pytest.raises(ScenarioError, match="seed: is required"):
        load(_write(tmp_path, MINIMAL.replace("seed = 0", "")))
    with pytest.raises(ScenarioError, match="duration_s: must cover the plan"):
        load(_write(tmp_path, MINIMAL.replace("duration_s = 3.0", "duration_s = 1.5")))


def test_table_schedule_rules(tmp_path):
    bad = MINIMAL + '\n[robot.impedance.proposed]\nshape = "table"\ntime_s = [0.0, 0.1]\n'
    bad += "damping_nspm = [100.0]\nstiffness_npm = [0.0, 0.0]\n"
    with pytest.raises(ScenarioError, match="same length"):
        load(_write(tmp_path, bad))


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


def test_override_unknown_key_and_table():
    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    with pytest.raises(ScenarioError, match=r"robot\.impedanse: unknown key"):
        apply_overrides(data, ["robot.impedanse.law=constant"])
    with pytest.raises(ScenarioError, match="is a table"):
        apply_overrides(data, ["robot.impedance=1"])
    out = apply_overrides(data, ["robot.impedance.constant.damping_nspm=20"])
    assert validate(out)["robot"]["impedance"]["constant"]["damping_nspm"] == 20.0
    assert data["robot"]["impedance"]["constant"]["damping_nspm"] == 16.0  # input untouched


def test_invalid_toml_is_one_line(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load(_write(tmp_path, "name = \n"))
    assert "invalid TOML" in str(info.value) and "\n" not in str(info.value)
