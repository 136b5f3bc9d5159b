"""Identification of the testbed's follower arm against its logged ground truth.

Acceptance (the identification issue): 18 perturbed Experiment 1 runs (3 amplitudes x 6
durations, 1 kHz, 0.05 N force noise, 1 µm encoder), each a forward and a backward movement;
the estimator sees only the encoder position and the controller's human force (as a lab would)
and detects the onsets itself. Its ensemble estimate is scored against the follower's logged
truth, aligned at the true onset of the arm's schedule (the "human schedule clock started"
event): RMS error over 0.02-0.4 s after onset under 10 % of the peak c, 20 % of the peak k and
30 % of the true m.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from coopcarry import channels as ch
from coopcarry.identification import Trial
from coopcarry.identification.io import observed_trial
from coopcarry.identification.pipeline import identify_ensemble, identify_samples
from coopcarry.scenario import load
from coopcarry.simulation import simulate

from ..conftest import SCENARIOS, run_cli

AMPLITUDES_M = (0.11, 0.15, 0.19)
DURATIONS_S = (0.4, 0.6, 0.8, 1.0, 1.2, 1.4)
CLOCK = "human schedule clock started"


def _overrides(amplitude: float, duration: float) -> list[str]:
    return [
        f"plan.movements=[{{to_m={amplitude}, duration_s={duration}, hold_s=1.5}}, "
        f"{{to_m=0.0, duration_s={duration}, hold_s=1.0}}]",
        f"duration_s={1.0 + 2 * duration + 3.0}",
    ]


@pytest.fixture(scope="module")
def perturbed_runs():
    """18 runs: (record, true onsets) with independent seeds."""
    out = []
    for i, amp in enumerate(AMPLITUDES_M):
        for j, dur in enumerate(DURATIONS_S):
            sc = load(
                SCENARIOS / "exp1_follower_perturbed.toml",
                overrides=_overrides(amp, dur),
                seed=2000 + 6 * i + j,
            )
            res = simulate(sc)
            assert res.fault is None
            onsets = [t for t, _, text in res.events if text.startswith(CLOCK)]
            assert len(onsets) == 2
            out.append((res.record, np.array(onsets)))
    return out


def _observed(record: np.ndarray) -> Trial:
    """What a lab has: encoder position and the force on the arm (minus the human force)."""
    x = record[:, ch.ENC_X]
    return observed_trial(record[:, ch.T], x, record[:, ch.F_HUMAN])


def _truth_profile(runs, grid: np.ndarray) -> np.ndarray:
    """Mean over the 36 movements of the logged (m, c, k) at true onset + grid, (J, 3)."""
    rows = []
    for rec, onsets in runs:
        t = rec[:, ch.T]
        for on in onsets:
            cols = (ch.TRUTH_M, ch.TRUTH_C, ch.TRUTH_K)
            rows.append(np.column_stack([np.interp(on + grid, t, rec[:, c]) for c in cols]))
    return np.mean(rows, axis=0)


@pytest.fixture(scope="module")
def ensemble(perturbed_runs):
    """The ensemble with the force channel's skew given as 0, as a lab that aligned its channels
    passes it (``identify --skew-s 0``). Searched jointly with the grip on these runs (arm 0.7 kg
    behind a 10 kN/m, 97 N s/m grip), the skew comes out a false 3 samples with a 44 kN/m grip,
    and the fit moves to m +26 %, c_inf -17 % (docs/identification.md)."""
    return identify_ensemble([_observed(rec) for rec, _ in perturbed_runs], skew_samples=0)


def test_detected_onsets_match_the_arm_schedule(perturbed_runs, ensemble):
    true = np.concatenate([on for _, on in perturbed_runs])
    err = ensemble.onsets_s - true
    assert err.size == 36
    assert np.max(np.abs(err)) < 0.03  # "accurate enough for parameters changing in tens of ms"
    assert abs(np.mean(err)) < 0.015


def test_ensemble_acceptance_on_18_perturbed_runs(perturbed_runs, ensemble):
    ens = ensemble.fit.ensemble
    g = ens.time_since_onset_s
    truth = _truth_profile(perturbed_runs, g)
    w = (g >= 0.02) & (g <= 0.4)
    est = np.column_stack([ens.mass_kg, ens.damping_nspm, ens.stiffness_npm])
    rms = np.sqrt(np.mean((est[w] - truth[w]) ** 2, axis=0))
    m_true = truth[w, 0].mean()
    c_peak, k_peak = truth[g <= 0.4, 1].max(), truth[g <= 0.4, 2].max()
    assert c_peak > 30.0 and k_peak > 300.0  # the truth really changes (s2: 35 N s/m, 400 N/m)
    assert rms[0] < 0.30 * m_true, rms[0] / m_true
    assert rms[1] < 0.10 * c_peak, rms[1] / c_peak
    assert rms[2] < 0.20 * k_peak, rms[2] / k_peak


def test_estimated_grip_is_the_scenes(ensemble):
    """The grip found from the data is the scenario's spring-damper between handle and hand.
    Measured: 12.9 kN/m, 10 ms (the grid's longest time constant) against 10 kN/m, 9.7 ms."""
    scene = load(SCENARIOS / "exp1_follower_perturbed.toml").scenario.scene
    k_true = scene.grip_stiffness_npm
    tau_true = scene.grip_damping_nspm / k_true
    grip = ensemble.grip
    assert 1.0 / grip.compliance_m_per_n == pytest.approx(k_true, rel=0.35)
    assert grip.time_constant_s == pytest.approx(tau_true, rel=0.3)


def test_fitted_origins_recover_the_logged_origin(perturbed_runs, ensemble):
    """The fitted stiffness origins recover the logged origin (TRUTH_X0) of each movement."""
    err = []
    k = 0
    for rec, onsets in perturbed_runs:
        t = rec[:, ch.T]
        for _ in onsets:
            on = ensemble.onsets_s[k]
            x_on = np.interp(on, t, rec[:, ch.ENC_X])
            x0 = np.interp(on + 0.05, t, rec[:, ch.TRUTH_X0])
            err.append(x_on + ensemble.fit.origins_m[k] - x0)
            k += 1
    assert np.sqrt(np.mean(np.square(err))) < 0.01


def test_recursive_estimates_one_row_per_sample_and_segments(perturbed_runs):
    rec, _ = perturbed_runs[7]
    res = identify_samples(_observed(rec), method="ff", regressor="physical")
    assert res.physical.shape == (rec.shape[0], 3)
    assert set(np.unique(res.segment)) == {0, 1}  # forward and back


@pytest.fixture(scope="module")
def run_folders(tmp_path_factory):
    base = tmp_path_factory.mktemp("idruns")
    dirs = []
    for i, (amp, dur) in enumerate([(0.15, 0.8), (0.11, 1.2), (0.19, 0.6), (0.15, 1.4)]):
        d = base / f"run{i}"
        args = ["run", "exp1_follower_perturbed", "--out", str(d), "--seed", str(50 + i)]
        for o in _overrides(amp, dur):
            args += ["--set", o]
        res = run_cli(*args)
        assert res.returncode == 0, res.stderr
        dirs.append(d)
    return dirs


def test_cli_on_run_folders_prints_truth_error(run_folders, tmp_path):
    out = tmp_path / "ens.csv"
    res = run_cli("identify", *map(str, run_folders), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "ensemble of 8 movements" in res.stdout
    assert "RMS error vs ground truth" in res.stdout
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ["time_since_onset_s", "mass_kg", "damping_nspm", "stiffness_npm"]
    out2 = tmp_path / "ff.csv"
    rrd = run_folders[0] / "run.rrd"
    res = run_cli("identify", str(rrd), "--method", "ff", "--out", str(out2))
    assert res.returncode == 0, res.stderr
    assert "RMS error vs ground truth" in res.stdout
    with open(out2, newline="") as fh:
        n = sum(1 for _ in fh) - 1
    sc = load(SCENARIOS / "exp1_follower_perturbed.toml", overrides=_overrides(0.15, 0.8))
    assert n == round(sc.scenario.duration_s / 1e-3) + 1  # one row per logged sample (t = 0..T)


def test_proposed_model_fit_recovers_the_arm_schedule(ensemble):
    """Parametric fit of the proposed model on the 18 perturbed runs vs subject s2's truth.

    Measured on these seeds: m +16 %, c0 -4 %, c_inf +3 %, k0 -1 %, k_inf -1 %, tau 0 % (the
    0.7 kg arm's inertial force is small beside its damping and stiffness; with the 1.65 kg
    arm of earlier versions m was +8 %)."""
    from coopcarry.identification.pipeline import fit_proposed
    from coopcarry.subjects import BUNDLED

    s = BUNDLED["s2"]
    fit = fit_proposed(ensemble)
    truth = {
        "mass_kg": (s.hand_mass_kg + 0.05, 0.20),  # hand + palm
        "damping0_nspm": (s.follower_c0_nspm, 0.15),
        "damping_inf_nspm": (s.follower_c_inf_nspm, 0.15),
        "stiffness0_npm": (s.follower_k0_npm, 0.15),
        "stiffness_inf_npm": (s.follower_k_inf_npm, 0.15),
        "tau_s": (s.follower_tau_s, 0.20),
    }
    for name, (value, rel) in truth.items():
        assert getattr(fit, name) == pytest.approx(value, rel=rel), name


def test_cli_fit_proposed_writes_a_schedule_an_experiment_2_scenario_runs(run_folders, tmp_path):
    import tomllib

    from coopcarry.scenario import read_toml, validate

    sched = tmp_path / "proposed.toml"
    res = run_cli(
        "identify",
        *map(str, run_folders),
        "--out",
        str(tmp_path / "e.csv"),
        "--fit-proposed",
        str(sched),
    )
    assert res.returncode == 0, res.stderr
    assert "proposed model fitted on 8 movements" in res.stdout
    table = tomllib.loads(sched.read_text())["robot"]["impedance"]["proposed"]
    assert table["shape"] == "exponential" and table["c0_nspm"] > table["c_inf_nspm"]
    # The table drops into an Experiment 2 scenario, which validates and runs.
    data = read_toml(SCENARIOS / "exp2_proposed.toml")
    data["robot"]["impedance"]["proposed"] = table
    sc = validate(data, source="merged")
    r = simulate(sc)
    assert r.fault is None
    assert np.max(r.record[:, ch.OBJ_X]) > 0.12 and np.min(r.record[:, ch.OBJ_X]) < -0.12
    # (With the arm's own k_inf of ~30 N/m the robot keeps pushing back during the holds, so
    # it stays in the movement state between a movement and the return: the human's values are
    # not the paper's robot model, whose stiffness decays to 0.)
    res = run_cli(
        "identify",
        str(run_folders[0]),
        "--method",
        "ff",
        "--out",
        str(tmp_path / "f"),
        "--fit-proposed",
        str(sched),
    )
    assert res.returncode == 2 and "--fit-proposed: needs --method ensemble" in res.stderr


def test_a_run_folder_input_and_its_log_are_one_input_and_not_an_output(run_folders):
    """A run folder is read from its run.rrd: `--out FOLDER/run.rrd` overwrote the log with
    the estimate CSV, and FOLDER with FOLDER/run.rrd read one run twice. Both are refused."""
    folder = run_folders[0]
    before = (folder / "run.rrd").read_bytes()
    res = run_cli("identify", str(folder), "--method", "batch", "--out", str(folder / "run.rrd"))
    assert res.returncode == 2 and "is one of the inputs" in res.stderr, res.stderr
    assert (folder / "run.rrd").read_bytes() == before
    res = run_cli("identify", str(folder), str(folder / "run.rrd"), "--out", "x.csv")
    assert res.returncode == 2 and "is given twice" in res.stderr, res.stderr
