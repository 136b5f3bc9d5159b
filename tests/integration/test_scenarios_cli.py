"""Bundled scenarios through the CLI: valid logs, metrics recomputed from the .rrd, exit codes."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import coopcarry
from coopcarry.metrics import rms
from coopcarry.rrd import read_properties, read_signals
from coopcarry.scenario import load, scenario_hash

from ..conftest import SCENARIOS, run_cli, run_python

BUNDLED = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
REQUIRED_ENTITIES = [
    "signals/object/position",
    "signals/object/velocity",
    "signals/reference/position",
    "signals/reference/velocity",
    "signals/robot/command_position",
    "signals/force/sensor",
    "signals/force/human",
    "signals/impedance/mass",
    "signals/impedance/damping",
    "signals/impedance/stiffness",
]


def _rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name in BUNDLED:
        res = run_cli("run", name, "--out", str(base / name))
        assert res.returncode == 0, res.stderr
        out[name] = base / name
    return out


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_run_writes_a_verifiable_log(runs, name):
    d = runs[name]
    assert {p.name for p in d.iterdir()} == {"run.rrd", "metrics.json", "scenario.toml"}
    res = subprocess.run(
        [_rerun_cli(), "rrd", "verify", str(d / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((d / "metrics.json").read_text())
    sig = read_signals(d / "run.rrd")
    for entity in REQUIRED_ENTITIES:
        t, v = sig[entity]
        assert t.size == metrics["summary"]["samples"], entity
        assert np.allclose(np.diff(t), 1e-3, atol=1e-9)  # 1 kHz on sim_time
    assert sig["signals/force/sensor"][1].shape[1] == 6
    # Recompute the errors against the plan from the log alone, over the plan window.
    t, v = sig["signals/object/velocity"]
    vr = sig["signals/reference/velocity"][1]
    lo, hi = metrics["summary"]["plan_window_s"]
    w = (t >= lo - 1e-9) & (t < hi - 1e-9)
    s = metrics["summary"]
    assert rms(v[w] - vr[w]) == pytest.approx(s["velocity_rmse_vs_plan_mps"], rel=1e-12)
    x, xr = sig["signals/object/position"][1], sig["signals/reference/position"][1]
    assert rms(x[w] - xr[w]) == pytest.approx(s["position_rmse_vs_plan_m"], rel=1e-12)
    props = read_properties(d / "run.rrd")
    assert (
        props["scenario"]["name"] == name
        and props["scenario"]["seed"] == metrics["scenario"]["seed"]
    )
    assert props["versions"]["mujoco"] == metrics["versions"]["mujoco"]
    # The resolved scenario written next to the run validates and reproduces the run's hash.
    res = run_cli("validate", str(d / "scenario.toml"))
    assert res.returncode == 0, res.stderr
    assert scenario_hash(load(d / "scenario.toml").scenario) == metrics["scenario"]["sha256"]


@pytest.mark.parametrize("name", ["exp2_proposed", "exp1_follower_perturbed"])
def test_two_identical_runs_give_equal_logs(runs, tmp_path, name):
    again = run_cli("run", name, "--out", str(tmp_path / "again"))
    assert again.returncode == 0, again.stderr
    res = subprocess.run(
        [
            _rerun_cli(),
            "rrd",
            "compare",
            str(runs[name] / "run.rrd"),
            str(tmp_path / "again" / "run.rrd"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_three_models_give_different_results(runs):
    rmse = {
        law: json.loads((runs[f"exp2_{law}"] / "metrics.json").read_text())["summary"][
            "velocity_error_fitted_mean"
        ]
        for law in ("proposed", "constant", "arbitrary")
    }
    assert len({round(v, 6) for v in rmse.values()}) == 3, rmse


@pytest.mark.parametrize("name", BUNDLED)
def test_switching_law_from_the_command_line_runs(tmp_path, name):
    res = run_cli(
        "run", name, "--out", str(tmp_path / "r"), "--set", 'robot.impedance.law="constant"'
    )
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    # Without a robot, or with a human in its place, there is no law to switch: the run says so.
    sc = coopcarry.load_scenario(name).scenario
    if not sc.robot.present:
        assert m["scenario"]["law"] == "none (human alone)"
    elif sc.human.partner.model != "none":  # a second human in the robot's place: no law
        assert m["scenario"]["law"] == "none (human partner)"
    else:
        assert m["scenario"]["law"] == "constant"


def test_default_run_from_an_empty_folder(tmp_path):
    res = run_cli("run", "--out", "out", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "exp2_proposed" in res.stdout and (tmp_path / "out" / "run.rrd").is_file()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["run", "--out", "x", "--set", "robot.impedance.law=spring"],
            "robot.impedance.law: must be one of",
        ),
        (["run", "--out", "x", "--set", "robot.nope=1"], "robot.nope: unknown key"),
        (
            ["run", "--out", "x", "--set", "sensor.force_noise_n=-2"],
            "sensor.force_noise_n: must be >= 0",
        ),
        (["run", "no_such_scenario", "--out", "x"], "no such file or bundled scenario"),
        (["run", "missing.toml", "--out", "x"], "missing.toml: <top level>: file not found"),
        (["run", "--out", "x", "--seed", "-1"], "seed: must be an integer >= 0"),
        (["run"], "--out"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, needle):
    res = run_cli(*args, cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_out_that_is_a_file_is_bad_input(tmp_path):
    (tmp_path / "taken").write_text("")
    res = run_cli("run", "--out", str(tmp_path / "taken"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "taken" in res.stderr and "Traceback" not in res.stderr


def test_validate_reports_each_bad_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIOS / "exp2_proposed.toml").read_text().replace("seed = 1", "seed = 1.5"))
    res = run_cli("validate", str(SCENARIOS / "exp2_proposed.toml"), str(bad))
    assert res.returncode == 2
    assert "exp2_proposed.toml: ok" in res.stdout
    assert res.stderr.strip() == f"coopcarry: {bad}: seed: must be an integer, got 1.5"


def test_failed_run_exits_1_with_a_clear_message(tmp_path):
    res = run_cli(
        "run", "--out", "r", "--set", "robot.impedance.virtual_mass_kg=0.05", cwd=tmp_path
    )
    assert res.returncode == 1
    assert "run failed" in res.stderr and "Traceback" not in res.stderr
    assert (tmp_path / "r" / "run.rrd").is_file() and not (tmp_path / "r" / "metrics.json").exists()


def test_list_and_validate_do_not_import_mujoco_or_rerun():
    code = (
        "import sys; from coopcarry.cli import main; "
        f"rc = main(['list']) + main(['validate', {str(SCENARIOS / 'exp1_follower.toml')!r}]); "
        "assert rc == 0; bad = [m for m in ('mujoco', 'rerun') if m in sys.modules]; "
        "assert not bad, bad"
    )
    res = run_python(code)
    assert res.returncode == 0, res.stderr
    for name in BUNDLED:
        assert name in res.stdout
