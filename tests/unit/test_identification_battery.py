"""The ensemble's defaults on data the testbed did not make (tests/identification_battery.py).

Default settings: no cutoff, no onset, no grip, no skew given. Each family has 18 trials;
the acceptance is RMS error over 0.02-0.4 s after the true onset under 10 % of the peak c,
20 % of the peak k and 30 % of m. The defaults never see the truth: the cutoff must follow the
perturbation's band, the skew of a deliberately skewed family must be found, the grip of the
compliant family must be found.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from dataclasses import replace

import numpy as np
import pytest

from ..identification_battery import BASE, FAMILIES, identify

#: Extra cases the tests below compare with the families: a low perturbation band (with a
#: coarse encoder, so a needlessly high cutoff costs), the same encoder at 5-40 Hz, and a force
#: channel two samples late.
EXTRA = {
    "low band, 10 um": replace(BASE, band_hz=(1.0, 6.0), encoder_m=1e-5),
    "high band, 10 um": replace(BASE, band_hz=(5.0, 40.0), encoder_m=1e-5),
    "skewed force": replace(BASE, skew_samples=2),
}


@pytest.fixture(scope="module")
def battery():  # type: ignore[no-untyped-def]
    """Every family and extra case once (seed 1): (estimate, errors, true onsets) by name,
    two at a time in fresh processes (the machines have two cores)."""
    cases = {**FAMILIES, **EXTRA}
    # One BLAS thread per worker: two workers on two cores, and the solves are tiny.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        results = pool.map(identify, cases.values())
        return dict(zip(cases, results, strict=True))


@pytest.mark.parametrize("family", list(FAMILIES))
def test_defaults_meet_the_acceptance_on_outside_data(battery, family: str) -> None:
    est, (m, c, k), true_onsets = battery[family]
    assert m < 0.30 and c < 0.10 and k < 0.20, (family, m, c, k, est.cutoff_hz)
    assert np.max(np.abs(est.onsets_s - true_onsets)) < 0.03


def test_true_onsets_fall_inside_the_printed_intervals(battery) -> None:
    """At least 95 % of the 270 true onsets of the battery lie in their 95 % interval."""
    inside = []
    for name in FAMILIES:
        est, _, true = battery[name]
        iv = est.onset_interval_s
        inside.append((iv[:, 0] <= true) & (true <= iv[:, 1]))
    share = float(np.mean(np.concatenate(inside)))
    assert share >= 0.95, share


def test_the_chosen_cutoff_follows_the_perturbation_band(battery) -> None:
    """With a 10 um encoder a needlessly high cutoff costs: a 1-6 Hz perturbation gets a lower
    cutoff than a 5-40 Hz one, which needs at least its band (the choice reads only the force
    and position)."""
    low = battery["low band, 10 um"][0]
    high = battery["high band, 10 um"][0]
    assert low.cutoff_hz < high.cutoff_hz, (low.cutoff_hz, high.cutoff_hz)
    assert high.cutoff_hz >= 32.0


def test_a_channel_skew_is_found_and_corrected(battery) -> None:
    """The force channel 2 samples late (separate acquisition boards): the skew is found and
    the estimate meets the acceptance."""
    est, (m, c, k), _ = battery["skewed force"]
    assert est.skew_samples == 2
    assert m < 0.30 and c < 0.10 and k < 0.20


def test_a_rigid_sensor_is_found_rigid_and_a_compliant_grip_is_found(battery) -> None:
    rigid = battery["base"][0]
    assert rigid.grip.stiffness_npm > 2e5  # rigid, or so stiff it changes nothing
    soft = battery["compliant sensor"][0]
    case = FAMILIES["compliant sensor"]
    assert 0.9 < soft.grip.stiffness_npm / case.grip_stiffness_npm < 1.1
    true_tau = 2 * case.grip_damping_ratio * np.sqrt(case.arm.mass_kg / case.grip_stiffness_npm)
    assert abs(soft.grip.time_constant_s - true_tau) < 0.001
    assert soft.skew_samples == 0
