"""Many carries in one MuJoCo model give each run exactly what it gives alone."""

import mujoco
import numpy as np
import pytest

from coopcarry.api import resolve_scenario_path
from coopcarry.assembly import assemble
from coopcarry.batch import batch_key
from coopcarry.rrd import read_signals
from coopcarry.runner import execute, execute_batch
from coopcarry.scenario import load
from coopcarry.scene import combine_scenes, scene_spec

SHORT = {"duration_s": 3.0, "plan.movements": [{"to_m": 0.12, "duration_s": 0.7, "hold_s": 0.8}]}


def _points(name, variants):
    path = resolve_scenario_path(name)
    return [load(path, overrides={**SHORT, **o}, seed=s) for o, s in variants]


def _both(loaded, tmp_path, *, log=False):
    runs = [(ld, assemble(ld), tmp_path / f"b{i}") for i, ld in enumerate(loaded)]
    assert len({batch_key(p) for _, p, _ in runs}) == 1
    batch = execute_batch(runs, log=log)
    alone = [execute(ld, tmp_path / f"a{i}", log=log) for i, ld in enumerate(loaded)]
    return batch, alone


def test_human_leads_copies_equal_their_runs_alone_to_the_bit(tmp_path):
    variants = [
        ({"robot.impedance.law": law, "human.subject": subj}, seed)
        for law in ("proposed", "constant", "arbitrary")
        for subj, seed in (("s1", 1), ("random", 7), ("s3", 2))
    ]
    variants.append(({"robot.impedance.proposed.shape": "table",
                      "robot.impedance.proposed.time_s": [0.0, 0.1, 0.3],
                      "robot.impedance.proposed.damping_nspm": [90.0, 40.0, 16.0],
                      "robot.impedance.proposed.stiffness_npm": [60.0, 10.0, 0.0]}, 3))  # fmt: skip
    # The comparison laws and sensor delays of different lengths, side by side in one model.
    variants += [({"robot.impedance.law": law, "sensor.delay_s": delay}, 5)
                 for law, delay in (("velocity_switched", 0.004), ("damping_decay", 0.0),
                                    ("intention_damping", 0.012))]  # fmt: skip
    # Leaders with an internal model of the law (felt-response clock, planned-start clock) and
    # without anticipation, beside the others.
    variants += [({"human.feedforward.model": "robot_law", "human.subject": "random"}, 8),
                 ({"human.feedforward.model": "robot_law", "robot.impedance.law": "arbitrary",
                   "human.feedforward.clock": "planned_start"}, 9),
                 ({"human.feedforward.anticipate_activation": False}, 10)]  # fmt: skip
    batch, alone = _both(_points("exp2_proposed", variants), tmp_path)
    for (b, shared), a in zip(batch, alone, strict=True):
        assert not shared and b.fault is None
        assert b.metrics == a.metrics
        assert [e for e in b.events] == [e for e in a.events]


def test_robot_leads_copies_equal_their_runs_alone_and_so_do_their_logs(tmp_path):
    variants = [({"human.subject": s}, seed) for s, seed in (("s1", 1), ("s2", 4), ("random", 9))]
    loaded = _points("exp1_follower_perturbed", variants)
    batch, alone = _both(loaded, tmp_path, log=True)
    for i, ((b, _), a) in enumerate(zip(batch, alone, strict=True)):
        assert b.metrics["summary"] == a.metrics["summary"]
        sb, sa = (
            read_signals(tmp_path / f"b{i}" / "run.rrd"),
            read_signals(tmp_path / f"a{i}" / "run.rrd"),
        )
        assert sb.keys() == sa.keys()
        for key in sa:
            assert np.array_equal(sb[key][1], sa[key][1], equal_nan=True), key


def test_a_copy_that_faults_stops_alone_and_leaves_the_others_exact(tmp_path):
    # A handle force limit below the protocol's forces: a protective stop, the copy's own (its
    # limit is in the message, as alone); the copies beside it run on, exactly.
    bad = {"safety.max_handle_force_n": 3.0}
    loaded = _points("exp2_proposed", [({}, 1), (bad, 1), ({"human.subject": "s1"}, 2)])
    batch, alone = _both(loaded, tmp_path)
    assert "safety.max_handle_force_n = 3 N" in str(alone[1].fault)
    assert batch[1][0].fault == alone[1].fault
    for k in (0, 2):
        assert batch[k][0].fault is None and batch[k][0].metrics == alone[k].metrics


def test_copies_in_one_model_step_bit_identically_to_the_model_alone():
    """The physics fact the batch rests on: 8 copies with different masses and grips, driven
    with independent random inputs for 3000 steps, equal their own models alone exactly."""
    from coopcarry._resources import models_dir

    path = models_dir() / "carry.xml"
    rng = np.random.default_rng(5)
    values = [dict(object_mass_kg=rng.uniform(0.5, 5), hand_mass_kg=rng.uniform(0.5, 2.5),
                   grip_stiffness_npm=rng.uniform(1e3, 2e4), grip_damping_nspm=30.0)
              for _ in range(8)]  # fmt: skip
    scenes = combine_scenes([scene_spec(path, **v) for v in values], source="test")
    m, d = scenes[0].model, scenes[0].data
    alone = []
    for v in values:
        spec = scene_spec(path, **v)
        for k in list(spec.keys):
            spec.delete(k)
        ms = spec.compile()
        alone.append((ms, mujoco.MjData(ms)))
    u = rng.standard_normal((3000, 8, 3)) * [0.05, 0.2, 10.0]
    worst = 0.0
    for k in range(3000):
        for c, s in enumerate(scenes):
            d.ctrl[[s.motor_ctrl, s.motor_ctrl + 1, s.muscle_ctrl]] = u[k, c]
            ms, ds = alone[c]
            ds.ctrl[:] = u[k, c]
            mujoco.mj_step(ms, ds)
        mujoco.mj_step(m, d)
        for c, s in enumerate(scenes):
            ds = alone[c][1]
            q = [s.rail_qpos, s.arm_qpos, s.grip_qpos]
            f = d.sensordata[s.ft_force_adr : s.ft_force_adr + 6]
            worst = max(worst, float(np.max(np.abs(d.qpos[q] - ds.qpos))),
                        float(np.max(np.abs(f - ds.sensordata[:6]))))  # fmt: skip
    assert worst == 0.0


@pytest.mark.parametrize("name", ["exp2_human_alone"])
def test_runs_the_batch_does_not_cover_have_no_batch_key(name):
    (ld,) = _points(name, [({}, 1)])
    assert batch_key(assemble(ld)) is None


def test_a_stop_signal_reaches_runs_in_other_threads_and_only_inside_the_block(tmp_path):
    """Batches stepped on threads (the sweep's ``batch`` executor): Ctrl-C in the main thread
    ends the run in another thread on its next check, with the main thread's words for it, and
    a run that starts after the signal too; outside the block the main thread's handler is
    back and a thread's run is not stopped by anything."""
    import signal
    import threading

    from coopcarry.batch import BatchSimulation, combined_parts
    from coopcarry.simulation import stop_signals_for_threads

    loaded = _points("exp2_proposed", [({"duration_s": 20.0}, 1), ({"duration_s": 20.0}, 2)])

    def batch():
        return BatchSimulation(combined_parts(loaded, [assemble(ld) for ld in loaded]))

    def in_thread(sim, started=None):
        out = []

        def go():
            if started is not None:
                started.set()
            out.extend(sim.run([[], []]))

        th = threading.Thread(target=go)
        th.start()
        return th, out

    before = signal.getsignal(signal.SIGINT)
    with stop_signals_for_threads() as caught:
        started = threading.Event()
        th, out = in_thread(batch(), started)
        started.wait()
        signal.raise_signal(signal.SIGINT)
        th.join()
        late, late_out = in_thread(batch())  # begun after the signal: stops on its first check
        late.join()
    assert caught == ["SIGINT"] and signal.getsignal(signal.SIGINT) is before
    for o in (*out, *late_out):
        assert o.shared and "interrupted (SIGINT)" in str(o.result.fault)
        assert o.result.fault.sim_time_s < 20.0
    assert all(o.result.fault.sim_time_s == 0.0 for o in late_out)
    th, out = in_thread(batch())  # outside the block: nothing stops a thread's run
    th.join()
    assert [o.result.fault for o in out] == [None, None]
