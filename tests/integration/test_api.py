"""The Python API (docs/api.md): run, load_scenario, RunResult, plug-in laws, entry points."""

import gc
import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import coopcarry
from coopcarry import impedance
from coopcarry.errors import ScenarioError
from coopcarry.rrd import read_run, read_signals

from ..conftest import ROOT, run_cli

SEED = 4  # not the bundled seed, so the --seed path is exercised
EXAMPLES = ROOT / "examples"
RUN_FILES = {"run.rrd", "metrics.json", "scenario.toml"}


def _env(*front: str) -> dict[str, str]:
    """The environment ``run_cli`` uses (``src`` first on PYTHONPATH), with ``front`` before it."""
    env = dict(os.environ)
    parts = [*front, str(ROOT / "src")]
    if env.get("PYTHONPATH"):
        parts.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(parts)
    return env


def _python(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
        check=False,
    )


@pytest.fixture(scope="module")
def proposed(tmp_path_factory):
    """``coopcarry.run`` of exp2_proposed with SEED, into a run folder."""
    out = tmp_path_factory.mktemp("api") / "proposed"
    r = coopcarry.run("exp2_proposed", seed=SEED, out=out)
    assert r.ok, r.fault
    return r


@pytest.fixture(scope="module")
def example_laws():
    """The example plug-ins of examples/plugin_law.py, registered under names of this module."""
    spec = importlib.util.spec_from_file_location("_api_plugin_law", EXAMPLES / "plugin_law.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve string annotations through sys.modules
    try:
        spec.loader.exec_module(mod)
        names = mod.register("test_api_exponential", "test_api_velocity")
        yield mod, names
    finally:
        sys.modules.pop(spec.name, None)
        for name in ("test_api_exponential", "test_api_velocity"):
            impedance._REGISTRY.pop(name, None)


# ---- run() and the CLI -----------------------------------------------------------------------


def test_run_metrics_equal_the_clis_metrics_json(proposed, tmp_path):
    res = run_cli("run", "exp2_proposed", "--seed", str(SEED), "--out", str(tmp_path / "cli"))
    assert res.returncode == 0, res.stderr
    cli = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    api = proposed.metrics
    assert api["scenario"] == cli["scenario"]  # same resolved scenario (hash), seed and law
    assert api["scenario"]["seed"] == SEED and api["versions"] == cli["versions"]
    assert api["summary"].keys() == cli["summary"].keys()
    for key, value in cli["summary"].items():
        assert api["summary"][key] == value, f"summary.{key}: API {api['summary'][key]!r}"
    assert len(api["movements"]) == len(cli["movements"]) == 4
    for k, (a, c) in enumerate(zip(api["movements"], cli["movements"], strict=True)):
        assert a.keys() == c.keys()
        for key, value in c.items():
            assert a[key] == value, f"movements[{k}].{key}: API {a[key]!r}, CLI {value!r}"


def test_dict_overrides_equal_set_strings():
    as_dict = coopcarry.load_scenario(
        "exp2_proposed",
        overrides={
            "robot.impedance.law": "constant",
            "sensor.force_noise_n": 0.1,
            "log.chunk_steps": 500,
            "plan.movements": [{"to_m": 0.19, "duration_s": 1.2}, {"to_m": 0.0, "duration_s": 1.2}],
        },
        seed=7,
    )
    as_set = coopcarry.load_scenario(
        "exp2_proposed",
        overrides=[
            "robot.impedance.law=constant",
            "sensor.force_noise_n=0.1",
            "log.chunk_steps=500",
            "plan.movements=[{to_m=0.19, duration_s=1.2}, {to_m=0.0, duration_s=1.2}]",
        ],
        seed=7,
    )
    assert as_dict.scenario == as_set.scenario
    assert as_dict.sha256 == as_set.sha256
    sc = as_dict.scenario
    assert sc.robot.impedance.law == "constant" and sc.log.chunk_steps == 500 and sc.seed == 7
    assert len(sc.plan.movements) == 2
    with pytest.raises(ScenarioError, match="a list of KEY=VALUE or a mapping"):
        coopcarry.load_scenario("exp2_proposed", overrides="robot.impedance.law=constant")


def test_out_writes_exactly_the_run_folder(proposed):
    d = proposed.out_dir
    assert {p.name for p in d.iterdir()} == RUN_FILES
    assert proposed.rrd_path == d / "run.rrd"
    assert json.loads((d / "metrics.json").read_text()) == proposed.metrics
    assert proposed.scenario.seed == SEED and proposed.info.seed == SEED
    assert proposed.info.law == "proposed" and proposed.info.human_leads
    assert proposed.wall_time_s > 0.0
    with pytest.raises(Exception, match="frozen"):
        proposed.scenario.seed = 1  # the scenario of a result is typed and frozen


def test_signals_are_read_lazily_and_equal_read_signals():
    r = coopcarry.run("exp2_constant", overrides={"duration_s": 10.5})
    assert r.ok
    assert r._signals is None  # nothing read yet
    sig = r.signals
    assert r._signals is sig and r.signals is sig  # read once, then kept
    ref = read_signals(r.rrd_path)
    assert sig.keys() == ref.keys()
    assert "signals/object/velocity" in sig
    for entity, (t, v) in ref.items():
        assert np.array_equal(sig[entity][0], t), entity
        assert np.array_equal(sig[entity][1], v, equal_nan=True), entity
    t, _ = sig["signals/object/velocity"]
    assert t.size == 10501 and t[-1] == pytest.approx(10.5)


def test_temporary_run_folder_goes_with_the_result():
    r = coopcarry.run("exp2_constant", overrides={"duration_s": 10.5})
    d = r.out_dir
    assert d.is_dir() and {p.name for p in d.iterdir()} == RUN_FILES
    del r
    gc.collect()
    assert not d.exists()


# ---- errors and faults -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("scenario", "overrides", "needle"),
    [
        ("exp2_proposed", {"sensor.force_noise_n": -1.0}, "sensor.force_noise_n: must be >= 0"),
        ("exp2_proposed", {"robot.impedance.rest.damping_nspm": math.nan}, "must be finite"),
        ("exp2_proposed", ["robot.impedance.virtual_mass_kg=true"], "must be a number"),
        ("exp2_proposed", {"robot.impedance.nope": 1}, "robot.impedance.nope: unknown key"),
        ("exp2_proposed", {"robot.impedance.law": "nope"}, "robot.impedance.law: must be one of"),
        ({"name": "x", "duration_s": "long"}, None, "<python>: duration_s: must be a number"),
        ({"name": "x", "plan": {"speed": 1}}, None, "plan.speed: unknown key (valid here:"),
        ("no_such_scenario", None, "no_such_scenario: <top level>: no such file or bundled"),
    ],
)
def test_bad_input_raises_one_line_scenario_error(tmp_path, scenario, overrides, needle):
    out = tmp_path / "never"
    with pytest.raises(ScenarioError) as info:
        coopcarry.run(scenario, overrides=overrides, out=out)
    msg = str(info.value)
    assert needle in msg and "\n" not in msg
    assert not out.exists()  # nothing written


def test_faulted_run_has_a_fault_no_metrics_and_a_readable_log(tmp_path):
    # A virtual mass far below the compensated handle mass makes the admittance unstable.
    r = coopcarry.run(
        "exp2_proposed", overrides={"robot.impedance.virtual_mass_kg": 0.05}, out=tmp_path / "f"
    )
    assert r.ok is False and r.metrics is None
    assert isinstance(r.fault, str) and "protective stop" in r.fault  # its forces grow with it
    assert {p.name for p in r.out_dir.iterdir()} == {"run.rrd", "scenario.toml"}
    assert any(level == "ERROR" for _, level, _ in r.events)
    log = read_run(r.rrd_path)
    assert log.recorded_metrics is None
    t, v = r.signals["signals/object/velocity"]
    assert 0.01 < t[-1] < 1.0 and np.all(np.isfinite(v))


# ---- examples --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("script", "needle"),
    [
        ("run_from_python.py", "closest to minimum jerk"),
        ("plugin_law.py", "example_exponential against the built-in"),
    ],
)
def test_examples_run(script, needle):
    res = _python(str(EXAMPLES / script), env=_env())
    assert res.returncode == 0, res.stderr
    assert needle in res.stdout


# ---- plug-in laws ----------------------------------------------------------------------------


def test_plugin_equals_its_builtin_twin(proposed, example_laws):
    _, (exponential, _) = example_laws
    twin = coopcarry.run("exp2_proposed", overrides={"robot.impedance.law": exponential}, seed=SEED)
    assert twin.ok and twin.info.law == exponential
    a, b = proposed.metrics["summary"], twin.metrics["summary"]
    assert a.keys() == b.keys()
    # The plug-in writes the closed form independently of the built-in; the float formula may
    # round differently in the last bit, so equality is asserted to 1e-12 relative.
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=1e-12, abs=0.0), key
    other = coopcarry.run(
        "exp2_proposed",
        overrides={"robot.impedance.law": exponential, f"robot.impedance.{exponential}.tau_s": 0.2},
        seed=SEED,
    )
    assert other.ok
    assert other.scenario.robot.impedance.selected.tau_s == 0.2
    key = "velocity_error_fitted_mean"
    rel = abs(other.metrics["summary"][key] / a[key] - 1.0)
    assert rel > 1e-3  # a different schedule moves the metric


def test_plugin_sub_table_is_validated_strictly(example_laws):
    _, (exponential, velocity) = example_laws
    key = f"robot.impedance.{exponential}"

    def error(overrides):
        with pytest.raises(ScenarioError) as info:
            coopcarry.load_scenario("exp2_proposed", overrides=overrides)
        return str(info.value)

    assert f"{key}.tau_s: must be > 0, got -1.0" in error({f"{key}.tau_s": -1.0})
    assert f"{key}.c0_nspm: must be finite" in error({f"{key}.c0_nspm": math.nan})
    assert f"{key}.k0_npm: must be a number" in error([f"{key}.k0_npm='50'"])
    msg = error({f"{key}.speed": 1.0})
    assert f"{key}.speed: unknown key" in msg
    assert "valid here: c0_nspm, c_inf_nspm, k0_npm, k_inf_npm, tau_s" in msg
    # The same rules for a sub-table written in the file (here: a mapping in TOML layout).
    data = {"name": "x", "robot": {"impedance": {"law": exponential, exponential: {"tau": 1}}}}
    with pytest.raises(ScenarioError, match=rf"{key}\.tau: unknown key \(valid here: c0_nspm"):
        coopcarry.load_scenario(data)
    # A ValueError of the constructor (__post_init__) names the sub-table.
    vkey = f"robot.impedance.{velocity}"
    msg = error({f"{vkey}.c_low_nspm": 50.0, f"{vkey}.c_high_nspm": 20.0})
    assert msg.endswith(f"{vkey}: c_high_nspm must be >= c_low_nspm")
    # Defaults are the built-in's; a valid value is taken.
    ok = coopcarry.load_scenario("exp2_proposed", overrides={"robot.impedance.law": exponential})
    params = ok.scenario.robot.impedance.selected
    builtin = ok.scenario.robot.impedance.laws["proposed"]
    for name in ("c0_nspm", "c_inf_nspm", "k0_npm", "k_inf_npm", "tau_s"):
        assert getattr(params, name) == getattr(builtin, name), name


def test_plugin_float_and_array_paths_agree(example_laws):
    mod, _ = example_laws
    t = np.array([-0.1, 0.0, 0.001, 0.05, 0.4, 3.0])
    x, v, f = np.zeros(6), np.array([0.1, -0.1, 0.1, 0.0, 0.2, -0.2]), np.array([1, 1, -1, 0, 2, 2])
    for law in (mod.ExponentialDamping(), mod.VelocityDependentDamping()):
        c, k = law.damping_stiffness(t, x, v, f.astype(float))
        assert c.shape == k.shape == (6,)
        for i in range(6):
            ci, ki = law.damping_stiffness(float(t[i]), 0.0, float(v[i]), float(f[i]))
            assert isinstance(ci, float) and isinstance(ki, float)
            assert ci == pytest.approx(c[i], rel=1e-15) and ki == pytest.approx(k[i], rel=1e-15)
    ref = impedance.make_law("proposed")
    c_ref, k_ref = impedance.evaluate(ref, t)
    c, k = impedance.evaluate(mod.ExponentialDamping(), t)
    assert np.allclose(c, c_ref, rtol=1e-15, atol=0) and np.allclose(k, k_ref, rtol=1e-15, atol=0)
    vd = mod.VelocityDependentDamping()  # lower damping accelerating, higher decelerating
    assert vd.damping_stiffness(0.1, 0.0, 0.2, 5.0)[0] < 10.1
    assert vd.damping_stiffness(0.1, 0.0, 0.2, -5.0)[0] > 39.9


def test_installed_entry_point_law_is_found_by_a_fresh_process(tmp_path):
    (tmp_path / "cc_testlaws.py").write_text(
        textwrap.dedent(
            '''
            from dataclasses import dataclass


            @dataclass(frozen=True)
            class Law:
                """Constant damping, installed through the coopcarry.laws entry-point group."""

                damping_nspm: float = 20.0

                def damping_stiffness(self, t_s, x_m, v_mps, f_n):
                    return self.damping_nspm, 0.0
            '''
        )
    )
    info = tmp_path / "cc_testlaws-0.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: cc_testlaws\nVersion: 0.0\n")
    (info / "entry_points.txt").write_text("[coopcarry.laws]\ncc_entry_law = cc_testlaws:Law\n")
    code = textwrap.dedent(
        """
        import coopcarry
        from coopcarry.impedance import registered_laws

        assert "cc_entry_law" in registered_laws()
        scenario = {
            "name": "entry_point_law",
            "robot": {"impedance": {"law": "cc_entry_law", "cc_entry_law": {"damping_nspm": 25.0}}},
        }
        r = coopcarry.run(scenario, seed=2)
        assert r.ok, r.fault
        assert r.info.law == "cc_entry_law" and r.metrics["scenario"]["law"] == "cc_entry_law"
        t, c = r.signals["signals/impedance/damping"]
        assert t[-1] == 14.0 and set(c.tolist()) == {100.0, 25.0}  # rest state, then the law
        print("ok", r.metrics["summary"]["velocity_error_fitted_mean"])
        """
    )
    res = _python("-c", code, env=_env(str(tmp_path)))
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ok ")


def test_mapping_overrides_take_python_values_and_name_bad_ones():
    with pytest.raises(ScenarioError, match=r"robot\.impedance\.proposed: is a table"):
        coopcarry.load_scenario(
            "exp2_proposed", overrides={"robot.impedance.proposed": {"tau_s": 0.2}}
        )
    with pytest.raises(ScenarioError, match=r"sensor\.force_noise_n: must be a number, got None"):
        coopcarry.load_scenario("exp2_proposed", overrides={"sensor.force_noise_n": None})
    ld = coopcarry.load_scenario(
        "exp2_proposed", overrides={"plan.movements": [{"to_m": 0.19, "duration_s": 1.2}]}
    )
    # The header of the resolved TOML names the override on one line: the file stays TOML.
    first = ld.to_toml().splitlines()[0]
    assert first.startswith("# Resolved scenario") and "to_m = 0.19" in first
    import tomllib

    assert tomllib.loads(ld.to_toml())["plan"]["movements"][0]["to_m"] == 0.19


def test_reseeding_a_loaded_scenario_keeps_its_folder(tmp_path):
    """A model next to the scenario file is still found after overrides or a new seed."""
    import shutil

    from coopcarry._resources import models_dir

    shutil.copy(models_dir() / "carry.xml", tmp_path / "mine.xml")
    (tmp_path / "s.toml").write_text(
        'name = "mine"\nduration_s = 10.5\n[scene]\nmodel = "mine.xml"\n'
    )
    ld = coopcarry.load_scenario(tmp_path / "s.toml")
    again = coopcarry.load_scenario(ld, seed=3, overrides={"sensor.force_noise_n": 0.0})
    assert again.path == ld.path and again.scenario.seed == 3
    r = coopcarry.run(again, out=tmp_path / "run")
    assert r.ok, r.fault


def test_scenarios_laws_and_results_pickle():
    """Process pools send scenarios to workers and results back."""
    import pickle
    from dataclasses import dataclass

    from coopcarry.impedance import ConstantLaw, ScheduleLaw

    ld = coopcarry.load_scenario("exp2_proposed", seed=4)
    back = pickle.loads(pickle.dumps(ld))
    assert back == ld and back.sha256 == ld.sha256
    for law in (ScheduleLaw(), ScheduleLaw(shape="linear"), ConstantLaw(20.0, 1.0)):
        copy = pickle.loads(pickle.dumps(law))
        assert copy == law
        assert copy.damping_stiffness(0.05, 0.0, 0.0, 0.0) == law.damping_stiffness(0.05, 0, 0, 0)

    @dataclass(frozen=True)
    class Raised(ScheduleLaw):  # a subclass's own method is not shadowed by the fast path
        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            c, k = super().damping_stiffness(t_s, x_m, v_mps, f_n)
            return c + 100.0, k

    assert Raised().damping_stiffness(10.0, 0.0, 0.0, 0.0)[0] == 116.0  # 16 + 100


def test_a_folder_named_like_a_bundled_scenario_does_not_hide_it(tmp_path, monkeypatch):
    """`coopcarry run exp2_constant --out exp2_constant` then `run exp2_constant` again: the
    name is the bundled scenario, not the run folder it left in the working directory."""
    from coopcarry.api import bundled_scenarios, resolve_scenario_path

    monkeypatch.chdir(tmp_path)
    (tmp_path / "exp2_constant").mkdir()
    assert resolve_scenario_path("exp2_constant") == bundled_scenarios()["exp2_constant"]
    (tmp_path / "mine").mkdir()
    assert str(resolve_scenario_path("mine")) == "mine"  # not bundled: a path, refused later
