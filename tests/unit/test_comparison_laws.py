"""The published comparison laws: each switching condition on synthetic state, by hand.

Expected values are worked out from the published descriptions (see
``coopcarry.comparison_laws``), not from the code: a flipped sign, a dropped ``abs``, a switch on
the accelerating side or a threshold read as ``<=`` fails one of these.
"""

import dataclasses
import math

import numpy as np
import pytest

import coopcarry
from coopcarry import channels as ch
from coopcarry.comparison_laws import DampingDecayLaw, IntentionDampingLaw, VelocitySwitchedLaw
from coopcarry.controller import ControllerState
from coopcarry.errors import ScenarioError
from coopcarry.impedance import make_law, registered_laws
from coopcarry.simulation import simulate


def test_the_comparison_laws_are_registered_under_their_names():
    laws = registered_laws()
    assert laws["velocity_switched"].cls is VelocitySwitchedLaw
    assert laws["damping_decay"].cls is DampingDecayLaw
    assert laws["intention_damping"].cls is IntentionDampingLaw


# --- Ikeura & Inooka 1995: low damping, switched to high on the decelerating side ----------


@pytest.mark.parametrize(
    ("v", "f", "expected", "why"),
    [
        (0.0, 0.0, 16.0, "at rest nothing decelerates"),
        (0.02, 5.0, 16.0, "slow but accelerating (the start): low"),
        (0.30, 0.0, 16.0, "decelerating but faster than the switch speed: low"),
        (0.03, 0.2, 100.0, "decelerating below the switch speed: high"),
        (-0.03, -0.2, 100.0, "the same pushing the other way"),
        (0.03, 0.48, 16.0, "f = c_low v exactly: neither accelerating nor decelerating"),
        (0.03, 0.47, 100.0, "just below c_low v: decelerating"),
        (0.0499, -1.0, 100.0, "just below the switch speed"),
        (0.0501, -1.0, 16.0, "just above it"),
        (-0.0501, 1.0, 16.0, "just above it, negative direction"),
    ],
)
def test_velocity_switched_damping_switches_where_published(v, f, expected, why):
    law = VelocitySwitchedLaw(low_damping_nspm=16.0, high_damping_nspm=100.0, switch_speed_mps=0.05)
    c, k = law.damping_stiffness(0.3, 0.1, v, f)
    assert (c, k) == (expected, 0.0), why


def test_velocity_switched_damping_ignores_time_and_position():
    law = make_law("velocity_switched")
    values = {law.damping_stiffness(t, x, 0.03, 0.2) for t in (0.0, 0.4, 3.0) for x in (-1, 0, 1)}
    assert values == {(100.0, 0.0)}


def test_velocity_switched_damping_rejects_a_high_value_below_the_low_one():
    with pytest.raises(ValueError, match="high_damping_nspm"):
        VelocitySwitchedLaw(low_damping_nspm=50.0, high_damping_nspm=20.0)


# --- Ikeura & Mizutani 1998: exponential damping, no stiffness ---------------------------------


def test_damping_decay_is_the_exponential_with_no_stiffness():
    law = DampingDecayLaw(c0_nspm=90.0, c_inf_nspm=10.0, tau_s=0.1)
    assert law.damping_stiffness(-0.5, 0.0, 0.0, 0.0) == (90.0, 0.0)  # before onset: c0
    assert law.damping_stiffness(0.0, 0.0, 0.0, 0.0) == (90.0, 0.0)
    c, k = law.damping_stiffness(0.1, 0.2, 0.3, 4.0)
    assert c == pytest.approx(10.0 + 80.0 / math.e, rel=1e-14) and k == 0.0
    assert law.damping_stiffness(0.1, -0.3, -1.0, -50.0) == (c, k)  # time only, not state
    assert law.damping_stiffness(2.0, 0.0, 0.0, 0.0)[0] == pytest.approx(10.0, abs=1e-6)
    t = np.array([0.0, 0.05, 0.1, 0.4])
    ca, ka = law.damping_stiffness(t, np.zeros(4), np.ones(4), np.ones(4))
    np.testing.assert_allclose(ca, 10.0 + 80.0 * np.exp(-t / 0.1), rtol=1e-14)
    assert np.array_equal(ka, np.zeros(4))


# --- Lecours et al. 2012: lower when accelerating, higher when decelerating --------------------


@pytest.mark.parametrize(
    ("v", "f", "expected", "why"),
    [
        (0.1, 5.0, 20.0, "e = 5 - 3 = 2 N, accelerating: 30 - 5*2"),
        (0.1, 1.0, 40.0, "e = 1 - 3 = -2 N, decelerating: 30 + 5*2"),
        (-0.1, -5.0, 20.0, "accelerating in the negative direction"),
        (-0.1, -1.0, 40.0, "decelerating in the negative direction"),
        (0.1, 3.0, 30.0, "e = 0: nominal"),
        (0.0, 4.0, 30.0, "at rest (v = 0): no direction to read, nominal"),
        (0.1, 20.0, 10.0, "strong acceleration: clipped at the minimum"),
        (0.1, -20.0, 100.0, "strong braking: clipped at the maximum"),
    ],
)
def test_intention_damping_follows_the_acceleration_sign(v, f, expected, why):
    law = IntentionDampingLaw(
        nominal_damping_nspm=30.0, gain_spm=5.0, min_damping_nspm=10.0, max_damping_nspm=100.0
    )
    c, k = law.damping_stiffness(0.2, 0.0, v, f)
    assert c == pytest.approx(expected, rel=1e-12), why
    assert k == 0.0


def test_intention_damping_needs_its_nominal_inside_its_bounds():
    with pytest.raises(ValueError, match="nominal"):
        IntentionDampingLaw(nominal_damping_nspm=5.0, min_damping_nspm=10.0)


@pytest.mark.parametrize("name", ["velocity_switched", "intention_damping", "damping_decay"])
def test_the_array_path_matches_the_float_path(name):
    """N carries evaluated at once give each carry's own float-path value."""
    rng = np.random.default_rng(3)
    law = make_law(name)
    t = rng.uniform(-0.1, 1.0, 400)
    x = rng.uniform(-0.2, 0.2, 400)
    v = rng.uniform(-0.3, 0.3, 400)
    f = rng.uniform(-10.0, 10.0, 400)
    ca, ka = law.damping_stiffness(t, x, v, f)
    for i in range(400):
        c, k = law.damping_stiffness(float(t[i]), float(x[i]), float(v[i]), float(f[i]))
        if name == "damping_decay":  # numpy's exp and math.exp may differ in the last bit
            assert ca[i] == pytest.approx(c, rel=1e-15) and ka[i] == k
        else:
            assert (ca[i], ka[i]) == (c, k)


def test_a_scenario_table_is_validated_like_every_law():
    with pytest.raises(ScenarioError, match="velocity_switched"):
        coopcarry.load_scenario(
            "exp2_proposed",
            overrides={
                "robot.impedance.law": "velocity_switched",
                "robot.impedance.velocity_switched.switch_speed_mps": -1.0,
            },
        )


# --- In the loop: the switch acts on the state the controller had --------------------------


def _run(law: str, **overrides):
    sc = coopcarry.load_scenario(
        "exp2_proposed", overrides={"robot.impedance.law": law, **overrides}, seed=4
    )
    rec = simulate(sc).record
    move = rec[1:, ch.CTRL_STATE] == ControllerState.MOVE
    v_start = rec[:-1, ch.CMD_V]  # the admittance velocity at the start of each period
    return rec[1:][move], v_start[move]


def test_in_a_run_velocity_switched_damping_goes_high_once_when_first_decelerating_slowly():
    """In each movement the damping is low up to the first tick decelerating below the
    switching speed, then high to the movement's end: one switch per movement, as published
    ("in a moment"), where the tick-by-tick rule chattered about 20 times a movement."""
    sc = coopcarry.load_scenario(
        "exp2_proposed", overrides={"robot.impedance.law": "velocity_switched"}, seed=4
    )
    rec = simulate(sc).record
    move = rec[1:, ch.CTRL_STATE] == ControllerState.MOVE
    starts = np.flatnonzero(np.diff(np.concatenate([[0], move.astype(int)])) == 1)
    ends = np.flatnonzero(np.diff(np.concatenate([move.astype(int), [0]])) == -1) + 1
    assert len(starts) == 4
    for a, b in zip(starts, ends, strict=True):
        rows, v = rec[1:][a:b], rec[:-1, ch.CMD_V][a:b]  # v at the start of each period
        f = rows[:, ch.F_HUMAN]
        rule = ((f - 16.0 * v) * v < 0.0) & (np.abs(v) < 0.05)
        first = int(np.argmax(rule))
        assert rule.any() and 0 < first < b - a - 10  # the switch is exercised mid-movement
        expected = np.where(np.arange(b - a) >= first, 100.0, 16.0)
        assert np.array_equal(rows[:, ch.IMP_C], expected)
        assert np.all(rows[:, ch.IMP_K] == 0.0)


def test_in_a_run_intention_damping_is_lower_while_accelerating():
    rows, v = _run("intention_damping")
    f = rows[:, ch.F_HUMAN]
    e = f - 30.0 * v
    c = rows[:, ch.IMP_C]
    accel, decel = e * v > 0, e * v < 0
    assert accel.sum() > 100 and decel.sum() > 100
    assert np.all(c[accel] <= 30.0) and np.all(c[decel] >= 30.0)
    np.testing.assert_allclose(c, np.clip(30.0 - np.sign(e * v) * 5.0 * np.abs(e), 10, 100))


# --- Every evaluation path against the published formulas ------------------------------------


def _published(name, law, t, v, f):
    """(c, k) written out from each law's published description (module docstrings)."""
    if name == "constant":
        return law.damping_nspm, law.stiffness_npm
    if name in ("proposed", "damping_decay"):
        e = math.exp(-max(t, 0.0) / law.tau_s)
        c = law.c_inf_nspm + (law.c0_nspm - law.c_inf_nspm) * e
        k = 0.0 if name == "damping_decay" else law.k_inf_npm + (law.k0_npm - law.k_inf_npm) * e
        return c, k
    if name == "arbitrary":
        s = min(max(t / law.ramp_s, 0.0), 1.0)
        return (law.c0_nspm + (law.c_inf_nspm - law.c0_nspm) * s,
                law.k0_npm + (law.k_inf_npm - law.k0_npm) * s)  # fmt: skip
    if name == "velocity_switched":
        lo, hi = law.low_damping_nspm, law.high_damping_nspm
        slowing = (f - lo * v) * v < 0.0
        return (hi if slowing and abs(v) < law.switch_speed_mps else lo), 0.0
    assert name == "intention_damping"
    cn, g = law.nominal_damping_nspm, law.gain_spm
    e = f - cn * v
    c = cn - g * abs(e) if e * v > 0 else (cn + g * abs(e) if e * v < 0 else cn)
    return min(max(c, law.min_damping_nspm), law.max_damping_nspm), 0.0


_POINTS = [(t, v, f) for t in (-0.1, 0.0, 0.05, 0.3, 2.0)
           for v, f in ((0.0, 0.0), (0.0, 5.0), (0.03, 5.0), (0.03, 0.48), (0.03, 0.2),
                        (-0.03, -0.2), (0.05, -1.0), (-0.05, 1.0), (0.0499, -1.0), (0.3, 0.0),
                        (-0.3, 20.0))]  # fmt: skip
_LAWS = ["constant", "proposed", "arbitrary", "velocity_switched", "damping_decay",
         "intention_damping"]  # fmt: skip


def _own_method(law):
    """The same law through its class's own damping_stiffness: a subclass that overrides the
    method gets no float fast path (coopcarry.impedance._FloatFastPath)."""
    cls = type(law)
    sub = type(
        "Sub", (cls,), {"damping_stiffness": lambda self, *a: cls.damping_stiffness(self, *a)}
    )
    return sub(*[getattr(law, f.name) for f in dataclasses.fields(law) if f.init])


@pytest.mark.parametrize("name", _LAWS)
def test_every_path_of_every_law_gives_the_published_value(name):
    """The float fast path, the class's own method, arrays of N carries, scalars against a
    time vector, and integer inputs all give the formula's value (to the last bit but for
    exp's), with floats for floats and the broadcast shape for arrays."""
    law = make_law(name)
    own = _own_method(law)
    assert "damping_stiffness" not in vars(own)
    for t, v, f in _POINTS:
        want = _published(name, law, t, v, f)
        for impl in (law, own):
            c, k = impl.damping_stiffness(t, 0.01, v, f)
            assert type(c) is float and type(k) is float, (name, t, v, f)
            assert (c, k) == pytest.approx(want, rel=1e-15, abs=0.0), (name, t, v, f, impl)
    t = np.array([p[0] for p in _POINTS])
    v = np.array([p[1] for p in _POINTS])
    f = np.array([p[2] for p in _POINTS])
    want = np.array([_published(name, law, *p) for p in _POINTS])
    for impl in (law, own):
        c, k = impl.damping_stiffness(t, np.zeros_like(t), v, f)
        assert c.shape == k.shape == t.shape
        np.testing.assert_allclose(np.stack([c, k], axis=1), want, rtol=1e-15, atol=0.0)
        # A state-dependent law given scalars mixed with arrays: the result takes the broadcast
        # shape, each entry its own value (a time-only law follows the form of the time).
        mixed = ((v, 0.2), (0.03, f)) if name in ("velocity_switched", "intention_damping") else ()
        for vm, fm in mixed:
            cm, km = impl.damping_stiffness(0.3, 0.0, vm, fm)
            assert cm.shape == km.shape == (len(_POINTS),)
            wm = [_published(name, law, 0.3, vi, fi) for vi, fi in np.broadcast(vm, fm)]
            np.testing.assert_allclose(np.stack([cm, km], axis=1), wm, rtol=1e-15, atol=0.0)
        # One carry's state against three times: the result takes the times' shape.
        c3, k3 = impl.damping_stiffness(
            np.array([0.0, 0.3, 2.0]), 0.0, np.array(0.03), np.array(0.2)
        )
        assert c3.shape == k3.shape == (3,)
    assert law.damping_stiffness(0, 0, 0, 0) == pytest.approx(_published(name, law, 0, 0, 0))


def test_boundary_parameters_are_accepted_and_bad_ones_named():
    assert (
        VelocitySwitchedLaw(low_damping_nspm=20.0, high_damping_nspm=20.0).high_damping_nspm == 20
    )
    with pytest.raises(ValueError, match=r"^high_damping_nspm must be >= low_damping_nspm$"):
        VelocitySwitchedLaw(low_damping_nspm=20.0, high_damping_nspm=19.0)
    for cn in (10.0, 100.0):  # at either bound
        IntentionDampingLaw(nominal_damping_nspm=cn, min_damping_nspm=10.0, max_damping_nspm=100.0)
    rule = r"^need min_damping_nspm <= nominal_damping_nspm <= max_damping_nspm$"
    with pytest.raises(ValueError, match=rule):
        IntentionDampingLaw(nominal_damping_nspm=101.0, max_damping_nspm=100.0)
