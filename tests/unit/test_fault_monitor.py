"""The fault injector and monitor alone (coopcarry.faults), packet by packet: every threshold at
its boundary, every reaction's timing counted by hand."""

import math

import pytest

from coopcarry import faults as F
from coopcarry.faults import Fault, FaultInjector, FaultMonitor, detections

DT = 1e-3


class Feed:
    """Feeds packets to a monitor with an advancing counter (unless told otherwise)."""

    def __init__(self, stuck_check: bool = True) -> None:
        self.mon = FaultMonitor(dt_s=DT, stuck_check=stuck_check)
        self.seq = 0
        self.t = 0.0

    def __call__(self, f, g=None, *, fresh=True, grip=True, f_ref=0.0):
        if fresh:
            self.seq += 1
        self.t += DT
        return self.mon.check(self.t, f, f if g is None else g, self.seq, grip, f_ref)


def _noisy(k: int) -> float:
    """A healthy reading that changes every sample (a live sensor's noise)."""
    return 2.0 + 0.01 * math.sin(0.7 * k)


def test_healthy_packets_pass_unchanged_and_nothing_is_logged():
    feed = Feed()
    for k in range(2000):
        f = _noisy(k)
        assert feed(f, f - 0.3, f_ref=0.3) == f
    assert feed.mon.events == [] and not feed.mon.holding and feed.mon.zero_n == 0.0


@pytest.mark.parametrize("bad", ["force", "torque"])
def test_either_reading_not_finite_holds(bad):
    feed = Feed()
    for k in range(10):
        feed(_noisy(k))
    f, g = (math.nan, 2.0) if bad == "force" else (2.0, math.nan)
    assert math.isnan(feed(f, g)) and feed.mon.holding
    assert [s[1:] for s in feed.mon.seen] == [("sensor reading not finite", "hold position")]


def test_a_hold_ends_after_exactly_recover_ticks_good_packets():
    feed = Feed()
    for k in range(10):
        feed(_noisy(k))
    for _ in range(5):
        assert math.isnan(feed(_noisy(0), fresh=False))  # the counter stalls: dropout
    assert feed.mon.seen[0][1] == "sensor packet counter stalled (dropout)"
    assert len(feed.mon.seen) == 1  # one detection for the whole episode
    for k in range(F.RECOVER_TICKS - 1):
        assert math.isnan(feed(_noisy(100 + k)))
    assert feed(_noisy(500)) == _noisy(500) and not feed.mon.holding
    level, text = feed.mon.events[-1][1:]
    assert level == "INFO" and text.startswith("fault cleared (sensor packet counter stalled")
    # A spike after the hold is a new detection (the hold forgot the old one).
    feed(_noisy(501))
    feed(_noisy(502) + 90.0)
    assert [s[2] for s in feed.mon.seen] == ["hold position", "reject the samples"]


def test_a_new_reason_while_holding_is_a_new_detection():
    feed = Feed()
    feed(1.0)
    feed(1.0, grip=False)
    feed(1.0, grip=False)
    feed(math.nan)
    assert [s[1] for s in feed.mon.seen] == [
        "grip switch open (grip lost)",
        "sensor reading not finite",
    ]


def test_a_stuck_packet_holds_after_exactly_stuck_ticks_repeats():
    feed = Feed()
    for k in range(10):
        feed(_noisy(k))
    for _ in range(F.STUCK_TICKS):  # the first of these is new, then STUCK_TICKS - 1 repeats
        assert feed(5.0) == 5.0
    assert not feed.mon.holding
    assert math.isnan(feed(5.0)) and feed.mon.seen[0][1] == "sensor reading stuck"
    quiet = Feed(stuck_check=False)
    assert all(quiet(5.0) == 5.0 for _ in range(3 * F.STUCK_TICKS))


def test_a_jump_beyond_the_step_is_rejected_while_it_lasts_then_taken_as_a_level():
    feed = Feed()
    feed(1.0)
    assert feed(1.0 + F.MAX_STEP_N) == 1.0 + F.MAX_STEP_N  # exactly the step: a hand could
    feed = Feed()
    feed(1.0)
    for _ in range(F.SPIKE_MAX_TICKS):
        assert feed(1.0 + F.MAX_STEP_N + 0.01) == 1.0  # the last good sample
    assert [s[1:] for s in feed.mon.seen] == [
        ("force reading jumped (spike)", "reject the samples")
    ]
    assert feed(1.0 + F.MAX_STEP_N + 0.01) == 1.0 + F.MAX_STEP_N + 0.01
    assert feed.mon.events[-1][1:] == ("WARN", "the jump lasts: accepted as a new level")
    # A spike that ends in time leaves no trace but its detection.
    feed = Feed()
    feed(1.0)
    assert feed(-80.0) == 1.0 and feed(1.1) == 1.1 and len(feed.mon.events) == 1


def test_no_spike_check_while_holding_nor_against_a_reading_from_before_a_hold():
    feed = Feed()
    feed(1.0)
    feed(1.0, grip=False)
    feed(60.0)  # the grip is back and snaps in: a jump, but not a spike
    assert [s[1] for s in feed.mon.seen] == ["grip switch open (grip lost)"]


def test_a_disagreement_is_re_zeroed_when_its_low_pass_passes_the_tolerance():
    gap = 1.5  # N: the force reads 1.5 N more than the torque says
    alpha = 1.0 - math.exp(-DT / F.CONSISTENCY_TAU_S)
    # gap (1 - (1 - alpha)^n) > TOLERANCE_N first at n:
    n = math.ceil(math.log(1.0 - F.TOLERANCE_N / gap) / math.log(1.0 - alpha))
    feed = Feed()
    outs = [feed(_noisy(k) + gap, _noisy(k)) for k in range(n + 200)]
    assert len(feed.mon.seen) == 1 and feed.mon.seen[0][2] == "re-zero the sensor"
    assert feed.mon.seen[0][1].startswith("force and torque disagree by +1.")
    assert feed.mon.seen[0][0] == pytest.approx(n * DT)
    assert outs[n - 2] == _noisy(n - 2) + gap  # not yet
    # From then on the low-passed offset is taken off: what is left decays as (1 - alpha)^k.
    left = gap * (1.0 - alpha) ** (n + 200)
    assert outs[-1] == pytest.approx(_noisy(n + 199) + left, abs=1e-12) and left < 0.01
    # The same disagreement explained by the handle's inertia (f_ref) is no fault.
    feed = Feed()
    assert all(feed(_noisy(k) + gap, _noisy(k), f_ref=gap) == _noisy(k) + gap for k in range(999))
    # Nor one just below the tolerance, however long.
    feed = Feed()
    below = F.TOLERANCE_N * 0.99
    assert all(feed(_noisy(k) + below, _noisy(k)) == _noisy(k) + below for k in range(3000))


def test_a_spike_after_a_re_zero_gives_the_last_good_sample_re_zeroed():
    feed = Feed()
    for k in range(1000):  # a 3 N offset on the force: re-zeroed, then fully taken off
        feed(_noisy(k) + 3.0, _noisy(k))
    assert feed.mon.rezeroing and feed.mon.zero_n == pytest.approx(3.0, abs=1e-3)
    good = feed(2.0 + 3.0, 2.0)
    zero = feed.mon.zero_n
    # The spike gives the last good reading less the offset: 5 - 3, not 5 + 3.
    assert feed(90.0, 2.0) == 5.0 - zero and good == pytest.approx(2.0, abs=1e-3)


def test_the_injector_applies_every_active_fault_whatever_the_order():
    inj = FaultInjector(
        (Fault("sensor_spike", 5.0, 0.0, 9.0), Fault("sensor_bias_step", 0.0, 0.0, 2.0)), DT
    )
    assert inj.packet(1.0, 1.0, 1.0)[0] == 3.0  # the first fault is not yet active


def test_the_injector_counts_packets_and_stalls_or_freezes_them():
    inj = FaultInjector((Fault("sensor_dropout", 0.003, 0.002),), DT)
    out = [inj.packet(k * DT, float(k), -float(k)) for k in range(7)]
    assert [o[2] for o in out] == [1, 2, 3, 3, 3, 4, 5]
    assert [o[0] for o in out] == [0.0, 1.0, 2.0, 2.0, 2.0, 5.0, 6.0]
    assert out[3][1] == -2.0  # both readings repeat the packet before
    inj = FaultInjector((Fault("sensor_stuck", 0.003, 0.002),), DT)
    out = [inj.packet(k * DT, float(k), 0.0) for k in range(7)]
    assert [o[2] for o in out] == [1, 2, 3, 4, 5, 6, 7]
    assert [o[0] for o in out] == [0.0, 1.0, 2.0, 2.0, 2.0, 5.0, 6.0]


def test_a_sensor_stuck_from_the_first_packet_repeats_that_packet():
    inj = FaultInjector((Fault("sensor_stuck", 0.0, 0.002),), DT)
    out = [inj.packet(k * DT, 3.0 + k, -1.0 - k) for k in range(3)]
    assert [o[:2] for o in out] == [(3.0, -1.0), (3.0, -1.0), (5.0, -3.0)]


def test_the_injected_offsets_in_their_own_units():
    spike = FaultInjector((Fault("sensor_spike", 0.002, 0.0, 50.0),), DT)
    assert [spike.packet(k * DT, 1.0, 1.0)[0] for k in range(5)] == [1, 1, 51, 1, 1]
    longer = FaultInjector((Fault("sensor_spike", 0.002, 0.002, 50.0),), DT)
    assert [longer.packet(k * DT, 1.0, 1.0)[0] for k in range(5)] == [1, 1, 51, 51, 1]
    bias = FaultInjector((Fault("sensor_bias_step", 0.002, 0.0, -3.0),), DT)
    out = [bias.packet(k * DT, 1.0, 1.0) for k in range(5)]
    assert [o[0] for o in out] == [1, 1, -2, -2, -2] and {o[1] for o in out} == {1.0}
    drift = FaultInjector((Fault("sensor_drift", 1.0, 0.0, 2.0),), DT)
    assert drift.packet(1.5, 0.0, 0.0)[0] == pytest.approx(1.0)  # 2 N/s for 0.5 s
    assert drift.packet(0.999, 0.0, 0.0)[0] == 0.0
    nan = FaultInjector((Fault("sensor_nan", 0.0, 0.001),), DT)
    f, g, _ = nan.packet(0.0, 1.0, 1.0)
    assert math.isnan(f) and math.isnan(g) and nan.packet(0.001, 1.0, 1.0)[:2] == (1.0, 1.0)


def test_grip_and_shove_windows():
    inj = FaultInjector(
        (Fault("grip_loss", 1.0, 0.5), Fault("human_shove", 2.0, 0.1, 40.0),
         Fault("human_shove", 2.05, 0.1, -15.0)),
        DT,
    )  # fmt: skip
    assert inj.grip_closed(0.999) and not inj.grip_closed(1.0) and not inj.grip_closed(1.499)
    assert inj.grip_closed(1.5)
    assert inj.push_n(1.999) == 0.0 and inj.push_n(2.0) == 40.0 and inj.push_n(2.06) == 25.0
    assert inj.push_n(2.12) == -15.0 and inj.push_n(2.15) == 0.0
    forever = Fault("grip_loss", 1.0)
    assert forever.active(1e6, DT) and not forever.active(0.9994, DT)


def test_detections_are_read_back_from_the_events_in_time_order():
    events = [
        (0.5, "INFO", "onset at x = +0.0000 m"),
        (2.0000000004, "WARN", f"{F.DETECTED}grip switch open (grip lost): hold position"),
        (1.25, "WARN", f"{F.DETECTED}force reading jumped (spike): reject the samples"),
        (1.5, "WARN", "rail limit reached"),
        (1.6, "INFO", f"{F.DETECTED}not a warning: ignored"),
    ]
    got = detections(events)
    assert got == [
        {"time_s": 1.25, "detected": "force reading jumped (spike)",
         "reaction": "reject the samples"},
        {"time_s": 2.0, "detected": "grip switch open (grip lost)", "reaction": "hold position"},
    ]  # fmt: skip
    assert set(F.REACTIONS) == set(F.KINDS) and set(F.MAGNITUDE_UNITS) <= set(F.KINDS)
