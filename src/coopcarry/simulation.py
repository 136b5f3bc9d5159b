"""The 1 kHz loop: sense -> law -> admittance -> motor set-points -> human -> mj_step -> record.

Simulated time is the time base (tick ``i`` is at ``t = i * dt``).  Addresses are resolved once
(:mod:`coopcarry.scene`), random numbers are drawn before the loop from generators spawned from
the scenario seed, and the loop writes one row per tick into a preallocated array: nothing is
allocated or logged per tick.

**Human force.**  The F/T sensor reads the wrench the carriage exerts on the handle subtree
(site frame).  Its x component is ``F_x = m_handle a - f_hand`` with ``f_hand`` the force of the
hand on the handle, so the controller uses ``f_h = -F_x,meas + m_comp a_cmd``: the measured
force with sign flipped, low-passed if configured, plus the handle's inertia compensated with
the admittance's own commanded acceleration (``sensor.handle_mass_compensation_kg``, default the
handle's 0.3 kg; 0 turns it off).  MuJoCo's sensor values after ``mj_step`` belong to the
pre-step state: a natural one-tick (1 ms) delay, as with a real sensor.

**Roles.**  ``plan.leader = "human"`` (Experiment 2): the human leads along the plan and the
robot follows with the variable-impedance law.  ``plan.leader = "robot"`` (Experiment 1): the
motor follows the plan and a passive follower arm with known impedance holds the handle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import channels as ch
from .admittance import Admittance
from .controller import FollowerController, OnsetRule
from .errors import RunFault, ScenarioError
from .filters import lowpass_alpha
from .human import FollowerArm, LeaderArm
from .impedance import ConstantLaw, ImpedanceLaw, make_law
from .perturbation import perturbation
from .scenario import Scenario, build_plan
from .scene import Scene, load_scene, resolve_model_path, warning_count
from .subjects import Subject, make_subject
from .trajectory import MovementPlan

__all__ = ["RunResult", "Simulation", "build_law", "build_plan"]


def build_law(sc: Scenario) -> ImpedanceLaw:
    """The robot law selected by ``robot.impedance.law``, from its own sub-table."""
    imp = sc["robot"]["impedance"]
    return make_law(imp["law"], imp[imp["law"]])


@dataclass
class RunResult:
    """Everything a run produced.

    Attributes:
        record: Per-tick record, shape ``(nrows, channels.NCHAN)``; rows up to a fault only.
        events: ``(time_s, level, text)`` events (onsets, rests, limits, faults).
        subject: The simulated human.
        plan: The leader's intended plan.
        dt_s: Control period [s].
        fault: The fault that stopped the run, if any.
    """

    record: np.ndarray
    events: list[tuple[float, str, str]]
    subject: Subject
    plan: MovementPlan
    dt_s: float
    fault: RunFault | None = None
    info: dict[str, Any] = field(default_factory=dict)


class Simulation:
    """A scenario built into a scene, a human and a robot controller, ready to run.

    Args:
        scenario: A resolved scenario (:func:`coopcarry.scenario.load`).
        scenario_dir: Folder of the scenario file (relative MJCF paths resolve there first).
        source: Name of the scenario's source for error messages (its file).
    """

    def __init__(
        self, scenario: Scenario, *, scenario_dir: Path | None = None, source: str = "scenario"
    ) -> None:
        self.sc = sc = scenario
        seeds = np.random.SeedSequence(sc["seed"]).spawn(4)
        # One generator per random source, always spawned in this order so that, e.g., changing
        # the subject does not change the sensor noise.
        self.rng_subject, self.rng_sensor, self.rng_motor, self.rng_perturbation = (
            np.random.default_rng(s) for s in seeds
        )
        hum = sc["human"]
        self.subject = make_subject(hum["subject"], self.rng_subject, hum["arm"])
        scene_cfg = sc["scene"]
        model_path = resolve_model_path(scene_cfg["model"], relative_to=scenario_dir)
        self.scene: Scene = load_scene(
            model_path,
            object_mass_kg=scene_cfg["object_mass_kg"],
            hand_mass_kg=self.subject.hand_mass_kg,
            grip_stiffness_npm=scene_cfg["grip_stiffness_npm"],
            grip_damping_nspm=scene_cfg["grip_damping_nspm"],
        )
        dt = sc["robot"]["control_period_s"]
        ratio = dt / self.scene.timestep_s
        self.substeps = round(ratio)
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-9:
            raise ScenarioError(
                source,
                "robot.control_period_s",
                f"must be a whole multiple of the model time step {self.scene.timestep_s:g} s",
            )
        self.dt_s = dt
        self.nstep = round(sc["duration_s"] / dt) + 1
        self.plan = build_plan(sc)
        self.law = build_law(sc)

    # ------------------------------------------------------------------------------------------
    def _precompute(self) -> dict[str, np.ndarray]:
        sc, n, dt = self.sc, self.nstep, self.dt_s
        t = np.arange(n) * dt
        x_ref, v_ref, a_ref = self.plan.evaluate(t)
        pert = sc["plan"]["perturbation"]
        x_pert, v_pert = perturbation(
            t,
            kind=pert["kind"],
            rms_m=pert["rms_m"],
            band_hz=(pert["band_hz"][0], pert["band_hz"][1]),
            n_components=pert["n_components"],
            window_s=(max(0.0, self.plan.movements[0].start_time_s - 0.5), float(t[-1])),
            rng=self.rng_perturbation,
        )
        sen = sc["sensor"]
        ft_noise = self.rng_sensor.standard_normal((n, 6)) * sen["force_noise_n"]
        motor_noise = self.rng_motor.standard_normal(n) * self.subject.motor_noise_n
        ff = sc["human"]["feedforward"]
        if ff["model"] == "constant":
            f_ff = ff["mass_kg"] * a_ref + ff["damping_nspm"] * v_ref
        elif ff["model"] == "robot_law":
            # Internal model = the robot's own law, clocked from each planned movement's start.
            m_load = self.sc["robot"]["impedance"]["virtual_mass_kg"] + self.scene.hand_mass_kg
            f_ff = m_load * a_ref
            for mv in self.plan.movements:
                window = (t >= mv.start_time_s) & (t < mv.end_time_s)
                c, k = self.law.evaluate(t[window] - mv.start_time_s)
                f_ff[window] += c * v_ref[window] + k * (x_ref[window] - mv.start_m)
        else:
            f_ff = np.zeros(n)
        return {
            "t": t,
            "x_ref": x_ref,
            "v_ref": v_ref,
            "a_ref": a_ref,
            "ft_noise": ft_noise,
            "motor_noise": motor_noise,
            "f_ff": f_ff,
            "x_pert": x_pert,
            "v_pert": v_pert,
        }

    def run(self, recorder: Any = None) -> RunResult:
        """Run the scenario; with a ``recorder`` stream chunks to it while simulating.

        A fault (non-finite state, MuJoCo warning) stops the run; the result then holds the
        record up to the fault and ``fault`` is set.  The recorder receives everything up to it.
        """
        sc, sce, n, dt = self.sc, self.scene, self.nstep, self.dt_s
        m, d = sce.model, sce.data
        pre = self._precompute()
        buf = np.full((n, ch.NCHAN), np.nan)
        chunk = sc["log"]["chunk_steps"]
        human_leads = sc["plan"]["leader"] == "human"
        sen = sc["sensor"]

        # Initial state: carriage and hand at the plan's start position.
        mujoco.mj_resetData(m, d)
        x0 = self.plan.start_m
        d.qpos[sce.rail_qpos] = x0
        d.qpos[sce.arm_qpos] = x0
        d.ctrl[sce.motor_ctrl] = x0
        mujoco.mj_forward(m, d)

        imp = sc["robot"]["impedance"]
        adm = Admittance(mass_kg=imp["virtual_mass_kg"], dt_s=dt, origin_m=x0)
        onset, end = sc["robot"]["onset"], sc["robot"]["end"]
        ctrl = FollowerController(
            law=self.law,
            rest=ConstantLaw(imp["rest"]["damping_nspm"], imp["rest"]["stiffness_npm"]),
            admittance=adm,
            rule=OnsetRule(
                mode=onset["mode"],
                force_threshold_n=onset["force_threshold_n"],
                velocity_threshold_mps=onset["velocity_threshold_mps"],
                end_velocity_mps=end["velocity_threshold_mps"],
                end_force_n=end["force_threshold_n"],
                end_hold_s=end["hold_s"],
                min_duration_s=end["min_duration_s"],
            ),
        )
        if human_leads:
            arm: LeaderArm | FollowerArm = LeaderArm(
                subject=self.subject,
                x_eq_m=pre["x_ref"],
                v_eq_mps=pre["v_ref"],
                f_ff_n=pre["f_ff"],
                noise_n=pre["motor_noise"],
                dt_s=dt,
            )
        else:
            fol = sc["human"]["follower"]
            arm = FollowerArm(
                subject=self.subject,
                noise_n=pre["motor_noise"],
                dt_s=dt,
                onset_velocity_mps=fol["onset_velocity_mps"],
                end_hold_s=fol["end_hold_s"],
                rest_origin_tau_s=fol["rest_origin_tau_s"],
                felt_lowpass_hz=fol["felt_lowpass_hz"],
                start_m=x0,
            )

        # ---- cached views and constants: nothing is looked up by name inside the loop --------
        qpos, qvel, qacc, ctrlv = d.qpos, d.qvel, d.qacc, d.ctrl
        sd, act_force = d.sensordata, d.actuator_force
        rq, rv, aq, av = sce.rail_qpos, sce.rail_qvel, sce.arm_qpos, sce.arm_qvel
        mc, mu, ma = sce.motor_ctrl, sce.muscle_ctrl, sce.motor_actuator
        fa = sce.ft_force_adr
        ta = sce.ft_torque_adr
        r0 = sce.site_rotation[0]  # world-x row of site->world rotation
        r00, r01, r02 = float(r0[0]), float(r0[1]), float(r0[2])
        m_handle = sce.handle_mass_kg
        m_comp = sen["handle_mass_compensation_kg"]
        bias = sen["force_bias_n"]
        alpha = lowpass_alpha(cutoff_hz=sen["lowpass_hz"], dt_s=dt)
        res = sen["position_resolution_m"]
        noise6 = pre["ft_noise"]
        noise_xw = (noise6[:, :3] @ sce.site_rotation[0]).tolist()
        t_list = pre["t"].tolist()
        x_ref, v_ref = pre["x_ref"].tolist(), pre["v_ref"].tolist()
        # The robot-leader's set-points: intended plan plus the identification perturbation.
        x_lead = (pre["x_ref"] + pre["x_pert"]).tolist()
        v_lead = (pre["v_ref"] + pre["v_pert"]).tolist()
        a_lead = (pre["a_ref"] + np.gradient(pre["v_pert"], dt)).tolist()
        nsub = self.substeps
        step = mujoco.mj_step
        m_virtual = adm.mass_kg
        truth_m = sce.hand_mass_kg if not human_leads else np.nan
        nan = np.nan
        a_cmd = 0.0
        fault: RunFault | None = None
        warn0 = warning_count(d)
        i_done = 0
        sd_raw = np.zeros((n, m.nsensordata))
        half_dt = 0.5 * dt
        ft_cols = [*range(fa, fa + 3), *range(ta, ta + 3)]

        # Sensor data after mj_step belong to the state the step started from (tick i's row);
        # the controller uses that reading one tick later: a natural 1 ms sensor delay.
        fx_w = r00 * float(sd[fa]) + r01 * float(sd[fa + 1]) + r02 * float(sd[fa + 2])
        f_meas = fx_w + bias  # measured reading of the initial state (before any noise sample)
        f_lp = f_meas  # the low-pass starts settled on it
        if not human_leads:  # a stiff position source: its servo is the robot's impedance
            imp_m, imp_c, imp_k = sce.robot_mass_kg, sce.motor_kv_nspm, sce.motor_kp_npm
        try:
            for i in range(n):
                t = t_list[i]
                # ---- sense: the reading of the previous tick's state ------------------------
                f_lp += alpha * (f_meas - f_lp)
                x_obj = float(qpos[rq])
                v_obj = float(qvel[rv])
                f_h = -f_lp + m_comp * a_cmd
                if human_leads:
                    # ---- law + admittance -> motor set-points --------------------------------
                    ctrl.step(t, f_h)
                    x_cmd, v_cmd = adm.position_m, adm.v_mps
                    a_cmd = adm.a_mps2
                    imp_m, imp_c, imp_k = m_virtual, ctrl.damping_nspm, ctrl.stiffness_npm
                    state = ctrl.state
                else:
                    x_cmd, v_cmd = x_lead[i], v_lead[i]
                    a_cmd = a_lead[i]
                    state = 2
                ctrlv[mc] = x_cmd
                ctrlv[mc + 1] = v_cmd
                # ---- human ------------------------------------------------------------------
                x_hand = float(qpos[aq])
                v_hand = float(qvel[av])
                if human_leads:
                    f_m = arm.step(i, x_hand, v_hand)  # type: ignore[call-arg]
                    eq = x_ref[i]
                    tc = tk = tx0 = tt = nan
                else:
                    f_m = arm.step(i, t, x_hand, v_hand)  # type: ignore[call-arg]
                    eq = nan
                    tc, tk, tx0 = arm.damping_nspm, arm.stiffness_npm, arm.x_start_m  # type: ignore[union-attr]
                    tt = arm.clock_s  # type: ignore[union-attr]
                # MuJoCo resets the state on ctrl beyond 1e10 (mjMAXVAL): stop before that.
                if not abs(x_cmd) + abs(v_cmd) + abs(f_m) < 1e9:  # also catches NaN
                    raise FloatingPointError("non-finite or huge motor set-point or muscle force")
                if abs(x_obj) > 10.0 or abs(x_hand) > 10.0:  # far beyond the +-0.4 m rail
                    raise FloatingPointError("the simulation diverged (carriage or hand > 10 m)")
                ctrlv[mu] = f_m
                # ---- physics ----------------------------------------------------------------
                step(m, d, nsub)
                if d.time < t + half_dt:  # MuJoCo reset the state (bad qacc): stop here
                    raise FloatingPointError(f"MuJoCo reset the simulation ({_warned(d)})")
                # ---- record: row i is the state at t, with its sensor data and acceleration -
                sd_raw[i] = sd  # one copy of all sensor data; F/T columns are filled per chunk
                fx_w = r00 * float(sd[fa]) + r01 * float(sd[fa + 1]) + r02 * float(sd[fa + 2])
                f_meas = fx_w + bias + noise_xw[i]
                a_obj = float(qacc[rv])
                enc = round(x_obj / res) * res if res > 0 else x_obj
                buf[i] = (
                    t,
                    x_obj,
                    v_obj,
                    a_obj,
                    x_ref[i],
                    v_ref[i],
                    x_cmd,
                    v_cmd,
                    float(act_force[ma]),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    f_h,
                    -fx_w + m_handle * a_obj,  # exact: the grip's force on the handle
                    imp_m,
                    imp_c,
                    imp_k,
                    state,
                    x_hand,
                    v_hand,
                    f_m,
                    eq,
                    truth_m,
                    tc,
                    tk,
                    tx0,
                    enc,
                    tt,
                )
                if (i + 1) % chunk == 0 or i == n - 1:
                    fault = self._check(buf, i_done, i + 1, d, warn0)
                    if fault is not None:
                        break
                    self._finish_ft(buf, sd_raw, ft_cols, noise6, bias, r0, slice(i_done, i + 1))
                    i_done = i + 1
                    if recorder is not None:
                        recorder.send(buf, i_done)
        except (ArithmeticError, ValueError) as exc:
            # Rows before tick i are complete; tick i itself is not recorded.
            fault = RunFault(f"{type(exc).__name__}: {exc} (unstable?)", t_list[i])
            buf[i:] = np.nan

        nrows = n if fault is None else self._fault_row(buf, i_done, n)
        self._finish_ft(buf, sd_raw, ft_cols, noise6, bias, r0, slice(i_done, nrows))
        record = buf[:nrows]
        if recorder is not None:
            recorder.send(buf, nrows)
        raw = ctrl.events + (arm.events if isinstance(arm, FollowerArm) else [])
        events = [(t_e, "INFO", f"{kind} at x = {x_e:+.4f} m") for t_e, kind, x_e in raw]
        events += self._limit_events(record)
        if fault is not None:
            events.append((fault.sim_time_s, "ERROR", str(fault)))
        return RunResult(record, events, self.subject, self.plan, dt, fault)

    # ------------------------------------------------------------------------------------------
    @staticmethod
    def _finish_ft(
        buf: np.ndarray,
        sd_raw: np.ndarray,
        ft_cols: list[int],
        noise6: np.ndarray,
        bias: float,
        r0: np.ndarray,
        rows: slice,
    ) -> None:
        """Fill the measured 6-axis F/T columns (raw + noise + bias) of ``rows``."""
        meas = sd_raw[rows][:, ft_cols] + noise6[rows]
        # The bias is declared along the motion axis (world x); express it in the site frame.
        meas[:, :3] += bias * r0
        buf[rows, ch.FT0 : ch.FT0 + 6] = meas

    def _check(
        self, buf: np.ndarray, start: int, end: int, d: mujoco.MjData, warn0: int
    ) -> RunFault | None:
        """Fault check once per chunk: non-finite values or MuJoCo warnings."""
        block = buf[start:end]
        core = block[:, [ch.OBJ_X, ch.OBJ_V, ch.CMD_X, ch.CMD_V, ch.F_HUMAN, ch.HAND_X]]
        bad = ~np.isfinite(core).all(axis=1)
        if bad.any():
            j = int(np.argmax(bad))
            return RunFault("non-finite state or command (unstable?)", float(block[j, ch.T]))
        if warning_count(d) > warn0:
            return RunFault(f"MuJoCo warning: {_warned(d)}", float(block[-1, ch.T]))
        return None

    @staticmethod
    def _fault_row(buf: np.ndarray, start: int, n: int) -> int:
        """Rows to keep at a fault: everything before the first non-finite row."""
        rows = buf[start:n, ch.T]
        valid = np.isfinite(buf[start:n, [ch.OBJ_X, ch.OBJ_V, ch.CMD_X, ch.F_HUMAN]]).all(axis=1)
        valid &= np.isfinite(rows)
        bad = np.flatnonzero(~valid)
        return start + (int(bad[0]) if bad.size else rows.size)

    def _limit_events(self, rec: np.ndarray) -> list[tuple[float, str, str]]:
        """Episodes of motor force saturation and of the carriage near a rail limit."""
        out: list[tuple[float, str, str]] = []
        sce = self.scene
        lo, hi = sce.rail_range_m
        checks = (
            (np.abs(rec[:, ch.MOTOR_F]) >= 0.999 * sce.motor_force_limit_n, "motor force limit"),
            ((rec[:, ch.OBJ_X] <= lo + 1e-3) | (rec[:, ch.OBJ_X] >= hi - 1e-3), "rail limit"),
        )
        for mask, what in checks:
            starts = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8)])) == 1)
            out += [(float(rec[j, ch.T]), "WARN", f"{what} reached") for j in starts]
        return out


_WARNINGS = [w for w in mujoco.mjtWarning.__members__ if w != "mjNWARNING"]


def _warned(d: mujoco.MjData) -> str:
    """Names of the MuJoCo warnings raised so far (for fault messages)."""
    names = [w for w, wd in zip(_WARNINGS, d.warning, strict=False) if wd.number > 0]
    return ", ".join(names) if names else "no warning recorded"
