"""Perturbations: requested RMS, zero mean, band, continuity, seeding."""

import numpy as np
import pytest

from coopcarry.perturbation import FADE_S, perturbation

T = np.arange(0, 6.0, 1e-3)


def _make(kind, seed=3, band=(3.0, 12.0)):
    return perturbation(
        T,
        kind=kind,
        rms_m=1e-3,
        band_hz=band,
        n_components=8,
        window_s=(0.5, 6.0),
        rng=np.random.default_rng(seed),
    )


@pytest.mark.parametrize("kind", ["multisine", "prbs"])
def test_rms_mean_continuity(kind):
    x, v = _make(kind)
    core = (T > 0.5 + FADE_S) & (T < 6.0 - FADE_S)
    assert np.sqrt(np.mean(x[core] ** 2)) == pytest.approx(1e-3, rel=0.1)
    assert abs(np.mean(x[core])) < 2e-4
    assert np.all(x[T < 0.5] == 0.0)
    # Continuous: no step bigger than the velocity explains, and a soft start at the window.
    assert np.max(np.abs(np.diff(x))) <= 1.05 * np.max(np.abs(v)) * 1e-3
    assert np.max(np.abs(x[(T >= 0.5) & (T < 0.505)])) < 1e-6


def test_multisine_power_is_in_band():
    x, _ = _make("multisine")
    spec = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1e-3)
    in_band = spec[(f >= 2.5) & (f <= 12.5)].sum()
    assert in_band / spec.sum() > 0.95


def test_seeded():
    a, _ = _make("multisine", seed=1)
    b, _ = _make("multisine", seed=1)
    c, _ = _make("multisine", seed=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_none_is_zero():
    x, v = _make("none")
    assert not x.any() and not v.any()


def test_an_experiment_1_run_is_assembled_without_importing_scipy():
    """The bundled perturbed Experiment 1 scenario (a multisine) is built without scipy, whose
    signal package alone cost 1.4-2 s of every such run's start-up; only the PRBS's filter
    imports it. Fails when a module-level scipy import comes back on the run's path."""
    from ..conftest import run_python

    code = (
        "import sys\n"
        "from coopcarry.api import load_scenario\n"
        "from coopcarry.assembly import assemble\n"
        "assemble(load_scenario('exp1_follower_perturbed'))\n"
        "print(sorted(m for m in sys.modules if m.startswith('scipy')))\n"
    )
    res = run_python(code)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "[]", res.stdout
