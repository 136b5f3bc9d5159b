"""RK4 admittance against analytic solutions and a high-accuracy solve_ivp reference."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coopcarry.admittance import Admittance, rk4_amplification
from coopcarry.impedance import ConstantLaw, ScheduleLaw


def _damped_step_response(t, m, c, k, f):
    """Analytic x(t), v(t) of m x'' + c x' + k x = f from rest (underdamped)."""
    wn = math.sqrt(k / m)
    zeta = c / (2 * math.sqrt(k * m))
    wd = wn * math.sqrt(1 - zeta**2)
    xs = f / k
    e = np.exp(-zeta * wn * t)
    x = xs * (1 - e * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    v = xs * e * (wn**2 / wd) * np.sin(wd * t)
    return x, v


def _simulate(adm, law, f, n):
    for i in range(n):
        adm.step(f, law.damping_stiffness, i * adm.dt_s)
    return adm.x_m, adm.v_mps


def test_rk4_error_falls_as_dt4_on_damped_oscillator():
    m, c, k, f, t_end = 2.0, 6.0, 800.0, 5.0, 0.5
    law = ConstantLaw(damping_nspm=c, stiffness_npm=k)
    x_true, v_true = _damped_step_response(np.array(t_end), m, c, k, f)
    errors = []
    dts = [4e-3, 2e-3, 1e-3]
    for dt in dts:
        adm = Admittance(mass_kg=m, dt_s=dt)
        x, v = _simulate(adm, law, f, round(t_end / dt))
        errors.append(math.hypot(x - x_true, (v - v_true) / 20.0))
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert all(3.7 < p < 4.3 for p in orders), (errors, orders)


def test_first_order_form_matches_exponential():
    c, k, f, dt = 16.0, 40.0, 3.0, 1e-3
    adm = Admittance(mass_kg=0.0, dt_s=dt)
    law = ConstantLaw(damping_nspm=c, stiffness_npm=k)
    n = 300
    x, v = _simulate(adm, law, f, n)
    t = n * dt
    assert x == pytest.approx(f / k * (1 - math.exp(-k * t / c)), rel=1e-10)
    assert v == pytest.approx(f / c * math.exp(-k * t / c), rel=1e-8)


@pytest.mark.parametrize("mass_kg", [1.0, 0.0])
def test_time_varying_law_against_solve_ivp(mass_kg):
    law = ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    dt, n = 1e-3, 800

    def force(t):  # smooth human-like force pulse [N]
        return 8.0 * math.sin(math.pi * min(t, 0.6) / 0.6) ** 2

    # Zero-order hold of the force over each control period, as in the loop.
    adm = Admittance(mass_kg=mass_kg, dt_s=dt)
    xs = []
    for i in range(n):
        adm.step(force(i * dt), law.damping_stiffness, i * dt)
        xs.append(adm.x_m)

    def rhs(t, y, f):  # f: the force held over the period [N]
        c, k = law.damping_stiffness(t, 0.0, 0.0, 0.0)
        if mass_kg > 0:
            return [y[1], (f - c * y[1] - k * y[0]) / mass_kg]
        return [(f - k * y[0]) / c]

    y0 = [0.0, 0.0] if mass_kg > 0 else [0.0]
    x_ref = [0.0]
    y = y0
    # Integrate period by period, the period's force held as an argument, so the ZOH steps are
    # exact (a force read from t inside rhs jumps at the period's end and costs 30x the steps).
    for i in range(n):
        span = (i * dt, (i + 1) * dt)
        sol = solve_ivp(
            rhs, span, y, method="DOP853", rtol=1e-12, atol=1e-14, args=(force(i * dt),)
        )
        y = sol.y[:, -1]
        x_ref.append(y[0])
    err = np.max(np.abs(np.array(xs) - np.array(x_ref[1:])))
    assert err < 1e-10, err
    assert max(np.abs(x_ref)) > 0.02  # the test moves something


def test_rebase_keeps_absolute_position():
    adm = Admittance(mass_kg=1.0, dt_s=1e-3, origin_m=0.1)
    adm.step(2.0, ConstantLaw(16.0, 0.0).damping_stiffness, 0.0)
    before = adm.position_m, adm.v_mps
    adm.rebase(adm.position_m)
    assert adm.x_m == 0.0 and (adm.position_m, adm.v_mps) == before


def test_bad_arguments():
    with pytest.raises(ValueError):
        Admittance(mass_kg=-1.0, dt_s=1e-3)
    with pytest.raises(ValueError):
        Admittance(mass_kg=1.0, dt_s=0.0)


@pytest.mark.parametrize("mass_kg", [1.0, 2.5, 0.0])
def test_commanded_acceleration_is_the_model_at_the_end_of_the_period(mass_kg):
    """a = (f - c v - k x) / m at the period's end (m > 0); the velocity's slope for m = 0."""
    law = ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    adm = Admittance(mass_kg=mass_kg, dt_s=1e-3)
    for i in range(300):
        v_before = adm.v_mps
        adm.step(2.0, law.damping_stiffness, i * 1e-3)
        c, k = law.damping_stiffness((i + 1) * 1e-3, 0.0, 0.0, 0.0)
        if mass_kg > 0:
            expected = (2.0 - c * adm.v_mps - k * adm.x_m) / mass_kg
            assert adm.a_mps2 == pytest.approx(expected, rel=1e-12, abs=1e-12)
        else:
            assert adm.a_mps2 == pytest.approx((adm.v_mps - v_before) / 1e-3, rel=1e-12)
    assert adm.a_mps2 != 0.0


def _one_period_map(mass_kg, c, k, dt):
    """The unforced RK4 period as a matrix, read off the integrator on unit initial states."""
    cols = []
    for x0, v0 in ((1.0, 0.0), (0.0, 1.0)):
        adm = Admittance(mass_kg=mass_kg, dt_s=dt)
        adm.x_m, adm.v_mps = x0, v0
        adm.integrate(0.0, c, k, c, k, c, k)
        cols.append((adm.x_m, adm.v_mps))
    return np.array(cols).T


@pytest.mark.parametrize(
    ("mass_kg", "c", "k"),
    [(1.0, 100.0, 100.0), (2.0, 30.0, 5e4), (0.5, 1e3, 0.0), (7.3, 16.0, 0.0), (1.0, 2787.0, 0.0)],
)
def test_rk4_amplification_is_the_spectral_radius_of_one_period(mass_kg, c, k):
    """For m > 0 the period maps (x, v) linearly; its spectral radius is the largest growth per
    period, whichever mode it belongs to (the slow one of an overdamped pair included)."""
    radius = max(abs(np.linalg.eigvals(_one_period_map(mass_kg, c, k, 1e-3))))
    assert float(rk4_amplification(mass_kg, c, k, 1e-3)) == pytest.approx(radius, rel=1e-11)


def test_rk4_amplification_of_the_first_order_form_and_degenerate_impedances():
    """m = 0: one mode, x' = -k/c x, so the period multiplies x by R(-k dt / c). No damping at
    all (division by zero) is unstable, and says so without a warning."""
    adm = Admittance(mass_kg=0.0, dt_s=1e-3)
    adm.x_m = 1.0
    adm.integrate(0.0, 16.0, 4e3, 16.0, 4e3, 16.0, 4e3)
    assert float(rk4_amplification(0.0, 16.0, 4e3, 1e-3)) == pytest.approx(abs(adm.x_m), rel=1e-12)
    assert float(rk4_amplification(0.0, 0.0, 100.0, 1e-3)) == math.inf
    assert float(rk4_amplification(0.0, 0.0, 0.0, 1e-3)) == math.inf  # 0 / 0
    both = rk4_amplification(1.0, [100.0, 3000.0], [100.0, 0.0], 1e-3)
    assert both.shape == (2,) and both[0] < 1.0 < both[1]


def test_step_evaluates_the_law_at_the_stage_times_with_the_periods_start_state():
    calls = []

    def law(t_s, x_m, v_mps, f_n):
        calls.append((t_s, x_m, v_mps, f_n))
        return 20.0 + 100.0 * abs(v_mps) + abs(f_n), 10.0 + 1e3 * abs(x_m)

    adm = Admittance(mass_kg=1.0, dt_s=1e-3)
    for i in range(20):
        x, v = adm.x_m, adm.v_mps
        c0, k0 = adm.step(3.0, law, 0.25 + i * 1e-3)
        t = 0.25 + i * 1e-3
        assert calls[-3:] == [(t, x, v, 3.0), (t + 0.5e-3, x, v, 3.0), (t + 1e-3, x, v, 3.0)]
        assert (c0, k0) == law(t, x, v, 3.0)
    assert adm.v_mps > 0.0 and adm.x_m > 0.0


def test_a_new_admittance_rests_at_its_origin_and_names_bad_arguments():
    adm = Admittance(mass_kg=2.0, dt_s=1e-3, origin_m=0.1)
    assert (adm.x_m, adm.v_mps, adm.a_mps2, adm.position_m) == (0.0, 0.0, 0.0, 0.1)
    with pytest.raises(ValueError, match=r"^mass_kg must be >= 0, got -1.0$"):
        Admittance(mass_kg=-1.0, dt_s=1e-3)
    with pytest.raises(ValueError, match=r"^dt_s must be > 0, got 0.0$"):
        Admittance(mass_kg=1.0, dt_s=0.0)
