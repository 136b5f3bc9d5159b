"""Minimum jerk (eq. 8) against its analytic properties and finite differences."""

import numpy as np
import pytest

from coopcarry.trajectory import Movement, MovementPlan, minimum_jerk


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


def _scalar_plan(plan: MovementPlan, t: float) -> tuple[float, float, float]:
    """A straightforward second implementation: the last movement started at or before t
    (rest at the plan's start before the first), eq. 8 written out for one sample."""
    current = None
    for mv in plan.movements:
        if t >= mv.start_time_s:
            current = mv
    if current is None:
        return plan.start_m, 0.0, 0.0
    d, amp = current.duration_s, current.end_m - current.start_m
    s = min(max((t - current.start_time_s) / d, 0.0), 1.0)
    x = current.start_m + amp * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = amp / d * (30 * s**2 - 60 * s**3 + 30 * s**4)
    a = amp / d**2 * (60 * s - 180 * s**2 + 120 * s**3)
    return x, v, a


# Hand-built, with a jump at the second start (0.5 after ending at 0.2): which movement a
# sample at a start time takes is then visible.
JUMPY = MovementPlan((Movement(0.3, 0.0, 0.2, 0.5, 0.2), Movement(1.0, 0.5, -0.1, 0.4, 0.0),
                      Movement(1.6, -0.1, 0.0, 0.3, 0.0)))  # fmt: skip


@pytest.mark.parametrize("order", ["sorted", "shuffled", "grid"])
def test_the_plan_agrees_with_a_sample_by_sample_evaluation(order):
    t = np.round(np.arange(-0.1, 2.2, 0.001), 6)  # hits every start time exactly
    if order == "shuffled":
        t = np.random.default_rng(0).permutation(t)
    if order == "grid":
        t = t[: 2 * 1150].reshape(2, 1150)  # any shape
    x, v, a = JUMPY.evaluate(t)
    want = np.vectorize(lambda s: _scalar_plan(JUMPY, s))(t)
    for got, ref in zip((x, v, a), want, strict=True):
        assert got.shape == t.shape
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    # At the second start the new movement's start position holds, not the old end.
    x1, v1, _ = JUMPY.evaluate(np.array([0.999, 1.0, 1.001]))
    assert x1[0] == pytest.approx(0.2) and x1[1] == 0.5 and v1[1] == 0.0


def test_sparse_sorted_samples_skip_movements_without_a_sample():
    """Sorted samples that jump over whole movements (a coarse plot, a resampled record): the
    movements between two samples have none, and the ones after them still count."""
    t = np.array([0.0, 0.32, 1.75])  # nothing in the second movement; mid-way in the third
    got = JUMPY.evaluate(t)
    want = np.vectorize(lambda s: _scalar_plan(JUMPY, s))(t)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)
    assert got[0][2] == pytest.approx(-0.05) and got[1][2] == pytest.approx(1.875 * 0.1 / 0.3)


def test_a_single_sample_and_an_empty_plan():
    x, v, a = JUMPY.evaluate(0.55)
    assert np.ndim(x) == 0 and float(x) == pytest.approx(_scalar_plan(JUMPY, 0.55)[0])
    empty = MovementPlan(())
    x, v, a = empty.evaluate(np.linspace(0, 1, 5))
    assert np.all(x == 0.0) and np.all(v == 0.0) and np.all(a == 0.0)
    assert (empty.start_m, empty.end_time_s, empty.window_end_s) == (0.0, 0.0, 0.0)


def test_ticks_are_the_plan_at_i_dt_and_read_only():
    x, v, a = JUMPY.evaluate_ticks(250, 1750, 1e-3)
    t = np.arange(250, 1750) * 1e-3
    for got, ref in zip((x, v, a), JUMPY.evaluate(t), strict=True):
        assert np.array_equal(got, ref) and not got.flags.writeable
    assert JUMPY.evaluate_ticks(250, 1750, 1e-3)[0] is x  # cached: one block for every caller


def test_segments_and_repeated_trials():
    with pytest.raises(
        ValueError, match=r"^targets_m, durations_s and holds_s must have the same length$"
    ):
        MovementPlan.from_segments(start_s=0.0, start_m=0.0, targets_m=[0.1, 0.0],
                                   durations_s=[1.0], holds_s=[1.0, 1.0])  # fmt: skip
    plan = MovementPlan.from_segments(start_s=1.0, start_m=0.0, targets_m=[0.1, 0.0],
                                      durations_s=[0.5, 0.5], holds_s=[1.0, 1.0])  # fmt: skip
    assert plan.repeated(1, 5.0) is plan
    rep = plan.repeated(3, 5.0)
    assert (rep.trials, rep.trial_period_s, rep.per_trial, len(rep.movements)) == (3, 5.0, 2, 6)
    for k in range(3):
        for mv, base in zip(rep.trial_movements(k), plan.movements, strict=True):
            assert mv.start_time_s == base.start_time_s + 5.0 * k
            assert (mv.start_m, mv.end_m, mv.duration_s, mv.hold_s) == (
                base.start_m, base.end_m, base.duration_s, base.hold_s)  # fmt: skip
    assert rep.window_end_s == 1.0 + 10.0 + 3.0
    with pytest.raises(ValueError, match=r"^the plan is already repeated$"):
        rep.repeated(2, 20.0)
