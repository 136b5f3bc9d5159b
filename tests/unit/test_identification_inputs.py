"""``coopcarry identify`` on testbed runs: what it takes from a recording, and its refusals.

The recording's reader (``coopcarry.rrd.read_signals``) is replaced by a dict of signals
written here, so each rule of :func:`read_run` is checked on values chosen by hand; reading a
real run end to end is in ``tests/integration/test_identify_runs.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coopcarry import rrd
from coopcarry.errors import ScenarioError
from coopcarry.identification.io import (
    ENC,
    FORCE,
    MIN_SAMPLES,
    TRUTH,
    observed_trial,
    read_input,
    read_run,
)

N = 120
DT = 1e-3


def _signals(n: int = N) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    t = np.arange(n) * DT + 2.0  # a run's clock need not start at zero
    x = 0.3 + 0.01 * np.arange(n)  # encoder position [m], not starting at zero
    fh = 5.0 + np.arange(n, dtype=float)  # the hand's force on the handle [N]
    sig = {ENC: (t, x), FORCE: (t.copy(), fh)}
    for i, entity in enumerate(TRUTH.values()):
        sig[entity] = (t.copy(), np.full(n, 10.0 * (i + 1)))
    return sig


@pytest.fixture
def run_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A run folder with a ``run.rrd`` whose signals are whatever the test puts in ``box``."""
    (tmp_path / "run.rrd").write_bytes(b"")
    box: dict[str, object] = {"signals": _signals()}

    def fake(path):  # type: ignore[no-untyped-def]
        box["path"] = Path(path)
        s = box["signals"]
        if isinstance(s, Exception):
            raise s
        return s

    monkeypatch.setattr(rrd, "read_signals", fake)
    return tmp_path, box


def test_the_observed_trial_is_the_encoder_and_the_next_ticks_force_negated() -> None:
    t = np.array([0.0, 0.001, 0.002, 0.003])
    x = np.array([0.5, 0.52, 0.55, 0.6])
    fh = np.array([1.0, 2.0, 4.0, 8.0])
    trial = observed_trial(t, x, fh)
    np.testing.assert_array_equal(trial.time_s, t)
    np.testing.assert_allclose(trial.position_m, [0.0, 0.02, 0.05, 0.1], atol=1e-15)
    # The force logged at tick i+1 is the reading of tick i's state; the last is held.
    np.testing.assert_array_equal(trial.force_n, [-2.0, -4.0, -8.0, -8.0])


def test_a_run_folder_gives_its_encoder_position_force_and_truth(run_dir) -> None:
    folder, box = run_dir
    rec = read_run(folder)
    assert box["path"] == folder / "run.rrd"
    assert rec.source == str(folder / "run.rrd")
    t, x = _signals()[ENC]
    np.testing.assert_array_equal(rec.trial.time_s, t)
    np.testing.assert_allclose(rec.trial.position_m, x - 0.3, atol=1e-12)
    np.testing.assert_array_equal(rec.trial.force_n[:3], [-6.0, -7.0, -8.0])
    assert rec.truth is not None
    assert set(rec.truth) == {"mass_kg", "damping_nspm", "stiffness_npm"}
    np.testing.assert_array_equal(rec.truth["mass_kg"], np.full(N, 10.0))
    np.testing.assert_array_equal(rec.truth["damping_nspm"], np.full(N, 20.0))
    np.testing.assert_array_equal(rec.truth["stiffness_npm"], np.full(N, 30.0))
    assert rec.notes == ()
    # The .rrd file itself, and read_input on either, read the same.
    assert read_run(folder / "run.rrd").source == rec.source
    assert read_input(folder).source == rec.source
    assert read_input(folder / "run.rrd").source == rec.source


@pytest.mark.parametrize(
    "spoil",
    [
        lambda s: s.pop(TRUTH["mass_kg"]),
        lambda s: s.__setitem__(TRUTH["damping_nspm"], (s[ENC][0][:-1], np.ones(N - 1))),
        lambda s: s[TRUTH["stiffness_npm"]][1].__setitem__(7, np.nan),
    ],
    ids=["one-missing", "other-length", "non-finite"],
)
def test_a_truth_that_is_incomplete_is_left_out_not_used(run_dir, spoil) -> None:
    folder, box = run_dir
    sig = _signals()
    spoil(sig)
    box["signals"] = sig
    rec = read_run(folder)
    assert rec.truth is None
    assert rec.trial.time_s.size == N  # the record itself is still read


def _message(folder: Path) -> str:
    with pytest.raises(ScenarioError) as exc:
        read_run(folder)
    return str(exc.value)


def test_a_missing_run_file_is_named(tmp_path: Path) -> None:
    msg = _message(tmp_path)
    assert str(tmp_path) in msg and "run.rrd" in msg and "no such file" in msg
    msg = _message(tmp_path / "elsewhere.rrd")
    assert "elsewhere.rrd" in msg and "no such file" in msg
    with pytest.raises(ScenarioError, match="no such file or run folder"):
        read_input(tmp_path / "nothing.csv")


def test_an_unreadable_recording_is_bad_input_naming_the_error(run_dir) -> None:
    folder, box = run_dir
    box["signals"] = ValueError("garbled chunk")
    msg = _message(folder)
    assert "not a readable .rrd (ValueError)" in msg and str(folder / "run.rrd") in msg


@pytest.mark.parametrize("entity", [ENC, FORCE])
def test_a_missing_signal_is_named(run_dir, entity: str) -> None:
    folder, box = run_dir
    sig = _signals()
    del sig[entity]
    box["signals"] = sig
    msg = _message(folder)
    assert entity in msg and "signal missing from the recording" in msg


def test_a_force_on_another_clock_is_refused(run_dir) -> None:
    folder, box = run_dir
    sig = _signals()
    t, f = sig[FORCE]
    sig[FORCE] = (t + 0.5 * DT, f)
    box["signals"] = sig
    assert "not sampled like the encoder position" in _message(folder)
    sig[FORCE] = (t[:-1], f[:-1])  # another length
    assert "not sampled like the encoder position" in _message(folder)


@pytest.mark.parametrize("entity", [ENC, FORCE])
def test_a_non_finite_sample_is_refused(run_dir, entity: str) -> None:
    folder, box = run_dir
    sig = _signals()
    sig[entity][1][50] = np.inf
    box["signals"] = sig
    msg = _message(folder)
    assert entity in msg and "contains non-finite values" in msg


def test_the_time_rules_of_a_run(run_dir) -> None:
    folder, box = run_dir
    box["signals"] = _signals(MIN_SAMPLES - 1)
    assert f"too short: {MIN_SAMPLES - 1} samples, need >= {MIN_SAMPLES}" in _message(folder)
    box["signals"] = _signals(MIN_SAMPLES)
    assert read_run(folder).trial.time_s.size == MIN_SAMPLES  # exactly the minimum is enough

    sig = _signals()
    t = sig[ENC][0]
    t[40] = t[39]  # a repeated time stamp: data row 41 (the header is row 1)
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    assert "must be strictly increasing (row 41 of the data)" in _message(folder)

    sig = _signals()
    t = sig[ENC][0]
    t[60:] += 0.2 * DT  # one step 1.2 ms long: data row 61
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    msg = _message(folder)
    assert "must be uniformly sampled (step 0.0012 s at data row 61" in msg
    assert f"mean {(t[-1] - t[0]) / (N - 1):.6g} s" in msg


def test_jitter_within_the_uniform_tolerance_is_accepted(run_dir) -> None:
    folder, box = run_dir
    sig = _signals()
    t = sig[ENC][0]
    t[60:] += 1e-7 * DT  # 1e-7 of a period: below the 1e-6 tolerance
    sig[FORCE] = (t.copy(), sig[FORCE][1])
    box["signals"] = sig
    assert read_run(folder).trial.time_s[60] == t[60]
