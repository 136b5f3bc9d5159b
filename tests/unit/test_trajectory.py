"""Minimum jerk (eq. 8) against its analytic properties and finite differences."""

import numpy as np
import pytest

from coopcarry.trajectory import MovementPlan, minimum_jerk


@pytest.mark.parametrize(
    ("x0", "xf", "dur"), [(0.0, 0.15, 1.0), (0.1, -0.09, 0.4), (-0.2, 0.0, 1.6)]
)
def test_boundary_conditions_and_peaks(x0, xf, dur):
    x, v, a = minimum_jerk([0.0, dur], start_m=x0, end_m=xf, duration_s=dur)
    assert x == pytest.approx([x0, xf], abs=1e-15)
    assert v == pytest.approx([0.0, 0.0], abs=1e-15)
    assert a == pytest.approx([0.0, 0.0], abs=1e-12)
    amp = xf - x0
    _, vmid, amid = minimum_jerk(dur / 2, start_m=x0, end_m=xf, duration_s=dur)
    assert float(vmid) == pytest.approx(1.875 * amp / dur, rel=1e-14)
    assert float(amid) == pytest.approx(0.0, abs=1e-12)
    # Peak acceleration 10 sqrt(3)/3 A/D^2 = 5.7735 A/D^2 at tau = 1/2 - sqrt(3)/6 = 0.2113.
    tau_pk = 0.5 - np.sqrt(3) / 6
    _, _, apk = minimum_jerk(tau_pk * dur, start_m=x0, end_m=xf, duration_s=dur)
    assert float(apk) == pytest.approx(10 * np.sqrt(3) / 3 * amp / dur**2, rel=1e-12)
    assert 10 * np.sqrt(3) / 3 == pytest.approx(5.7735, abs=1e-4)
    # The peak of |v| over a dense grid is at the midpoint.
    t = np.linspace(0, dur, 10001)
    _, vv, _ = minimum_jerk(t, start_m=x0, end_m=xf, duration_s=dur)
    assert np.max(np.abs(vv)) == pytest.approx(1.875 * abs(amp) / dur, rel=1e-8)


def test_derivatives_match_finite_differences():
    t = np.linspace(-0.2, 1.4, 16001)
    x, v, a = minimum_jerk(t, start_m=0.02, end_m=0.17, duration_s=1.1, t0_s=0.1)
    h = t[1] - t[0]
    assert np.max(np.abs(np.gradient(x, h) - v)) < 1e-5
    assert np.max(np.abs(np.gradient(v, h) - a)) < 1e-3
    # Rests before the start and after the end.
    assert np.all(x[t < 0.1] == 0.02) and np.allclose(x[t > 1.2], 0.17)


def test_plan_move_hold_move():
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.15, 0.0], durations_s=[1.0, 0.5], holds_s=[2.0, 1.0]
    )
    mv0, mv1 = plan.movements
    assert (mv0.start_time_s, mv0.end_time_s, mv1.start_time_s) == (1.0, 2.0, 4.0)
    assert mv1.start_m == 0.15 and mv1.amplitude_m == -0.15
    x, v, _ = plan.evaluate([0.5, 1.5, 3.0, 4.25, 6.0])
    assert x[0] == 0.0 and x[2] == 0.15 and x[4] == 0.0
    assert x[1] == pytest.approx(0.075) and x[3] == pytest.approx(0.075)
    assert v[1] == pytest.approx(1.875 * 0.15) and v[3] == pytest.approx(-1.875 * 0.15 / 0.5)
    assert plan.end_time_s == 4.5


def test_invalid_duration():
    with pytest.raises(ValueError, match="duration_s"):
        minimum_jerk(0.0, start_m=0, end_m=1, duration_s=0.0)
