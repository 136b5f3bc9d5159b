"""The one assembly step: a resolved scenario becomes the parts of a run.

This is the only module that reads the fields of a :class:`~coopcarry.scenario.Scenario`.  It
builds, from one scenario:

* the random generators, one per source, spawned from the scenario seed in a fixed order
  (subject, sensor noise, motor noise, perturbation), so changing one source never changes
  another;
* the **scene** (MJCF with the scenario's masses and grip), the **subject**, the leader's
  **plan**, the robot's **law**, the **sensor model**;
* the **role** (:mod:`coopcarry.roles`): who leads, with its controller, its arm and the
  per-block inputs they need (references, feedforward, noise, perturbation), generated block by
  block so memory does not grow with the run's length;
* :class:`RunInfo`, the plain facts the run folder, the log and the reports need.

Everything downstream (the loop, the recorder, metrics, reports) takes these typed parts.  New
human models, faults and batched runs plug in here.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputFileError, ScenarioError
from .faults import Fault
from .impedance import ConstantLaw, law_entry, registered_laws
from .safety import SafetyEnvelope
from .scenario import LoadedScenario, Scenario, validate
from .subjects import Subject, make_subject
from .trajectory import MovementPlan

#: Order in which the per-source generators are spawned from the scenario seed.
RANDOM_SOURCES = ("subject", "sensor", "motor", "perturbation", "perception", "partner")

#: The law a run without a robot reports (``robot.present = false``).
NO_ROBOT_LAW = "none (human alone)"
#: The law a run with a second human in the robot's place reports (``human.partner``).
HUMAN_PARTNER_LAW = "none (human partner)"


def _law_name(sc: Scenario, law: str) -> str:
    if not sc.robot.present:
        return NO_ROBOT_LAW
    return HUMAN_PARTNER_LAW if sc.human.partner.model != "none" else law


@dataclass(frozen=True)
class RunInfo:
    """What the run folder, the log and the reports say about a run.

    Attributes:
        name: Scenario name.
        seed: Root seed.
        leader: ``"human"`` or ``"robot"``.
        law: Registered name of the robot's law.
        subject: Subject name.
        sha256: Hash of the resolved scenario.
        source: Where the scenario came from (for messages).
        toml: The resolved scenario as TOML.
        resolved_toml: ``toml`` with a header naming the source and overrides.
        duration_s: Simulated time [s].
        control_period_s: Control period [s].
        chunk_steps: Ticks per block sent to the log.
        world_rate_hz: Rate of the 3D poses in the log [Hz].
    """

    name: str
    seed: int
    leader: str
    law: str
    subject: str
    sha256: str
    source: str
    toml: str
    resolved_toml: str
    duration_s: float
    control_period_s: float
    chunk_steps: int
    world_rate_hz: float

    @property
    def human_leads(self) -> bool:
        """Experiment 2 (the human leads) rather than Experiment 1."""
        return self.leader == "human"


def plan_of(sc: Scenario) -> MovementPlan:
    """The leader's intended minimum-jerk plan (every trial: ``human.leader.trials`` repeats of
    the protocol, ``duration_s`` apart)."""
    p = sc.plan
    return MovementPlan.from_segments(
        start_s=p.start_s,
        start_m=p.start_m,
        targets_m=[m.to_m for m in p.movements],
        durations_s=[m.duration_s for m in p.movements],
        holds_s=[m.hold_s for m in p.movements],
    ).repeated(sc.human.leader.trials, sc.duration_s)


def run_duration_s(sc: Scenario) -> float:
    """Simulated time of a run: ``duration_s`` per trial [s]."""
    return sc.duration_s * sc.human.leader.trials


def trial_schedule(
    sc: Scenario, object_mass_kg: float, dt_s: float
) -> tuple[tuple[int, float], ...]:
    """``(first tick, object body mass [kg])`` of each trial whose object mass changes
    (``scene.object_added_mass_by_trial_kg``; empty: none)."""
    added = sc.scene.object_added_mass_by_trial_kg
    out: list[tuple[int, float]] = []
    last = object_mass_kg
    for k, extra in enumerate(added):
        mass = object_mass_kg + float(extra)
        if k == 0 or mass != last:
            out.append((round(k * sc.duration_s / dt_s), mass))
        last = mass
    return tuple(out)


def run_info(loaded: LoadedScenario, subject_name: str) -> RunInfo:
    """The :class:`RunInfo` of a loaded scenario."""
    sc = loaded.scenario
    return RunInfo(
        name=sc.name,
        seed=sc.seed,
        leader=sc.plan.leader,
        law=_law_name(sc, sc.robot.impedance.law),
        subject=subject_name,
        sha256=loaded.sha256,
        source=loaded.source,
        toml=loaded.toml_body,
        resolved_toml=loaded.to_toml(),
        duration_s=run_duration_s(sc),
        control_period_s=sc.robot.control_period_s,
        chunk_steps=sc.log.chunk_steps,
        world_rate_hz=sc.log.world_rate_hz,
    )


@dataclass(frozen=True)
class LoggedRun:
    """What metrics need of a run whose log is read back: its plan, identity and block size."""

    plan: MovementPlan
    name: str
    seed: int
    leader: str
    law: str
    chunk_steps: int


def logged_run(toml_text: str, *, source: str) -> LoggedRun:
    """Validate the resolved scenario stored in a run log and return its plan and identity.

    Raises:
        InputFileError: The stored scenario is not valid TOML.
        ScenarioError: It breaks a rule (e.g. written by another version).
    """
    try:
        data = tomllib.loads(toml_text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(source, f"scenario property is not valid TOML: {exc}") from None
    logged_law = str(data.get("robot", {}).get("impedance", {}).get("law", ""))
    if logged_law and logged_law not in registered_laws():
        # A law registered only in the process that made the run: the log still holds its name
        # and parameters; its plan and identity need no law, so check the rest without it.
        imp = data["robot"]["impedance"]
        laws = registered_laws()
        data["robot"]["impedance"] = {
            k: v for k, v in imp.items() if k in ("virtual_mass_kg", "rest") or k in laws
        }
    sc = validate(data, source=f"{source} (scenario property)")
    return LoggedRun(
        plan_of(sc), sc.name, sc.seed, sc.plan.leader,
        _law_name(sc, logged_law or sc.robot.impedance.law),
        sc.log.chunk_steps,
    )  # fmt: skip


def scene_source(loaded: LoadedScenario, hand_mass_kg: float) -> tuple[Any, dict[str, Any]]:
    """The MJCF file of a scenario and the values :func:`coopcarry.scene.scene_spec` sets in it."""
    from .scene import resolve_model_path

    sc = loaded.scenario
    model_dir = loaded.path.parent if loaded.path is not None else None
    partner = sc.human.partner.model != "none"  # a second human moves the carriage
    robot_stage = sc.robot.present and not partner
    values = {
        "object_mass_kg": sc.scene.object_mass_kg,
        "hand_mass_kg": hand_mass_kg,
        "grip_stiffness_npm": sc.scene.grip_stiffness_npm,
        "grip_damping_nspm": sc.scene.grip_damping_nspm,
        "robot_present": sc.robot.present,
        "carriage_massless": partner,
        # the rail's friction is the robot stage's: none without it or with a human in its place
        "rail_coulomb_n": sc.robot.friction.coulomb_n if robot_stage else 0.0,
        "rail_viscous_nspm": sc.robot.friction.viscous_nspm if robot_stage else 0.0,
    }
    return resolve_model_path(sc.scene.model, relative_to=model_dir), values


@dataclass
class RunParts:
    """A scenario built into the parts of a run (see the module docstring)."""

    info: RunInfo
    scene: Any  # coopcarry.scene.Scene (MuJoCo), typed loosely to keep this import light
    subject: Subject
    plan: MovementPlan
    law: Any
    sensor: Any  # coopcarry.sensor.SensorModel
    role: Any  # coopcarry.roles.Role
    nstep: int
    substeps: int
    sensor_rng: np.random.Generator
    #: Ticks between a set-point and the servo acting on it (``robot.servo.latency_s``).
    servo_latency_ticks: int = 0
    #: ``(first tick, mass [kg])``: the object body's mass from that tick on (changed loads).
    object_mass_schedule: tuple[tuple[int, float], ...] = ()
    #: ``(time_s, kind, position_m)`` events of the protocol (trial starts).
    protocol_events: tuple[tuple[float, str, float], ...] = ()
    #: |human force| estimate at the handle that stops the run (``safety.max_handle_force_n``;
    #: infinite when no robot acts) [N].
    max_handle_force_n: float = math.inf
    #: The faults injected into the run (``[[faults]]``), in time order.
    faults: tuple[Any, ...] = ()
    #: Run the controller's fault monitor (:mod:`coopcarry.faults`; Python loop only).
    fault_monitor: bool = False


def assemble(loaded: LoadedScenario, *, person_leads: bool = False) -> RunParts:
    """Build every part of a run from a loaded scenario.

    ``person_leads``: a person leads in the simulated human's place (``coopcarry play``): the
    robot's controller as the scenario makes it, a :class:`~coopcarry.roles.PersonLeads` role
    (the scenario must be one where the human leads and a robot follows).

    Raises:
        ScenarioError: A value that only the compiled model can check (the control period).
        SceneError: The MJCF file does not load or lacks a required name.
    """
    from .admittance import Admittance
    from .controller import FollowerController, OnsetRule
    from .human import FeedbackErrorLearner, LeaderArm, PartnerModel
    from .roles import HumanAlone, HumanLeads, HumanPair, PersonLeads, RobotLeads
    from .scene import load_scene
    from .sensor import SensorModel

    sc = loaded.scenario
    rngs = dict(
        zip(
            RANDOM_SOURCES,
            # spawn(n)'s first children do not depend on n: adding a source changed no other
            (np.random.default_rng(s) for s in np.random.SeedSequence(sc.seed).spawn(6)),
            strict=True,
        )
    )
    hum = sc.human
    subject = make_subject(hum.subject, rngs["subject"], hum.arm.model_dump())
    model_path, values = scene_source(loaded, subject.hand_mass_kg)
    scene = load_scene(model_path, **values)
    dt = sc.robot.control_period_s
    ratio = dt / scene.timestep_s
    substeps = round(ratio)
    if substeps < 1 or abs(ratio - substeps) > 1e-9:
        raise ScenarioError(
            loaded.source,
            "robot.control_period_s",
            f"must be a whole multiple of the model time step {scene.timestep_s:g} s",
        )
    nstep = round(run_duration_s(sc) / dt) + 1
    plan = plan_of(sc)
    imp = sc.robot.impedance
    law = law_entry(imp.law).build(imp.selected)
    sen = sc.sensor
    r0 = scene.site_rotation[0]  # world-x row of site->world: the motion axis in the site frame
    sensor = SensorModel(
        noise_n=sen.force_noise_n,
        bias_n=sen.force_bias_n,
        lowpass_hz=sen.lowpass_hz,
        handle_mass_compensation_kg=sen.handle_mass_compensation_kg,
        position_resolution_m=sen.position_resolution_m,
        axis_site=(float(r0[0]), float(r0[1]), float(r0[2])),
        dt_s=dt,
        delay_ticks=round(sen.delay_s / dt),
    )
    motor_rng = rngs["motor"]
    x0 = plan.start_m

    def times(i0: int, i1: int) -> np.ndarray:
        return np.arange(i0, i1) * dt

    if sc.plan.leader == "human":
        ff = hum.feedforward
        m_load = imp.virtual_mass_kg + scene.hand_mass_kg
        partner = None
        if ff.model in ("robot_law", "human_like"):
            onset = sc.robot.onset
            partner = PartnerModel(
                law=law if ff.model == "robot_law" else _human_like_law(sc),
                movements=tuple(
                    (mv.start_time_s, mv.end_time_s, mv.start_m) for mv in plan.movements
                ),
                clock=ff.clock,
                use_force=onset.mode in ("force", "either", "both"),
                use_velocity=onset.mode in ("velocity", "either", "both"),
                need_both=onset.mode == "both",
                force_threshold_n=onset.force_threshold_n,
                velocity_threshold_mps=onset.velocity_threshold_mps,
            )

        def leader_inputs(i0: int, i1: int) -> dict[str, np.ndarray]:
            t = times(i0, i1)
            x_ref, v_ref, a_ref = plan.evaluate_ticks(i0, i1, dt)
            if ff.model == "constant":
                f_ff = ff.mass_kg * a_ref + ff.damping_nspm * v_ref
            elif ff.model in ("robot_law", "human_like"):
                # The inertia of the plan; the law's part is clocked online (PartnerModel).
                f_ff = m_load * a_ref
            else:
                f_ff = np.zeros(t.size)
            noise = motor_rng.standard_normal(t.size)  # unit samples: the arm scales them
            return {"x_eq": x_ref, "v_eq": v_ref, "f_ff": f_ff, "noise": noise}

        def leader_arm() -> Any:
            if hum.leader.model == "ofc":
                return _ofc_arm(sc, scene, subject, plan, law, dt, nstep, rngs["perception"])
            ad = hum.leader.adaptation
            learner = None
            if ad.model == "feedback_error":
                period = round(sc.duration_s / dt)
                _, v_ref, a_ref = plan.evaluate_ticks(0, period, dt)
                learner = FeedbackErrorLearner(
                    basis=np.column_stack([a_ref, v_ref]), rate=ad.rate, retention=ad.retention
                )
            return LeaderArm(
                subject=subject,
                dt_s=dt,
                start_m=plan.start_m,
                partner=partner,
                anticipate_activation=ff.anticipate_activation,
                learner=learner,
            )

    if person_leads and follower_limits(loaded).follows is not None:
        raise ScenarioError(
            loaded.source, "plan.leader",
            f"a person can lead only where a robot follows; here {follower_limits(loaded).follows}",
        )  # fmt: skip
    if sc.plan.leader == "human" and not sc.robot.present:
        role: Any = HumanAlone(arm=leader_arm(), inputs=leader_inputs)
    elif sc.plan.leader == "human" and hum.partner.model != "none":
        partner_rng = rngs["partner"]
        mate = make_subject(hum.partner.subject, partner_rng, {})
        mate_arm = _follower_arm(sc, mate, dt, x0)
        role = HumanPair(
            arm=leader_arm(),
            inputs=leader_inputs,
            partner=mate_arm,
            partner_noise=lambda i0, i1: partner_rng.standard_normal(i1 - i0),
            admittance=Admittance(
                mass_kg=mate.hand_mass_kg + sc.scene.object_mass_kg, dt_s=dt, origin_m=x0
            ),
            partner_mass_kg=mate.hand_mass_kg,
        )
    elif sc.plan.leader == "human":
        onset, end = sc.robot.onset, sc.robot.end
        controller = FollowerController(
            envelope=envelope_of(sc, scene),
            law=law,
            rest=ConstantLaw(imp.rest.damping_nspm, imp.rest.stiffness_npm),
            admittance=Admittance(mass_kg=imp.virtual_mass_kg, dt_s=dt, origin_m=x0),
            rule=OnsetRule(
                mode=onset.mode,
                force_threshold_n=onset.force_threshold_n,
                velocity_threshold_mps=onset.velocity_threshold_mps,
                end_velocity_mps=end.velocity_threshold_mps,
                end_force_n=end.force_threshold_n,
                end_hold_s=end.hold_s,
                min_duration_s=end.min_duration_s,
            ),
        )
        if person_leads:
            role = PersonLeads(controller=controller, virtual_mass_kg=imp.virtual_mass_kg)
        else:
            role = HumanLeads(
                controller=controller,
                arm=leader_arm(),
                inputs=leader_inputs,
                virtual_mass_kg=imp.virtual_mass_kg,
            )
    else:
        pert = _perturbation(sc, plan, nstep, dt, rngs["perturbation"])

        def robot_inputs(i0: int, i1: int) -> dict[str, np.ndarray]:
            x_ref, v_ref, a_ref = plan.evaluate_ticks(i0, i1, dt)
            noise = motor_rng.standard_normal(i1 - i0)  # unit samples: the arm scales them
            if pert is not None:  # the robot-leader's set-points: plan plus perturbation
                x_ref = x_ref + pert[0][i0:i1]
                v_ref = v_ref + pert[1][i0:i1]
                a_ref = a_ref + pert[2][i0:i1]
            return {"x": x_ref, "v": v_ref, "a": a_ref, "noise": noise}

        role = RobotLeads(
            arm=_follower_arm(sc, subject, dt, x0),
            inputs=robot_inputs,
            servo_mass_kg=scene.robot_mass_kg,
            servo_damping_nspm=scene.motor_kv_nspm,
            servo_stiffness_npm=scene.motor_kp_npm,
            truth_mass_kg=scene.hand_mass_kg,
        )
    faults = tuple(
        sorted(
            (Fault(f.kind, f.start_s, f.duration_s, f.magnitude) for f in sc.faults),
            key=lambda f: f.start_s,
        )
    )
    if any(f.kind == "grip_loss" for f in faults) and scene.grip_equality < 0:
        i = next(i for i, f in enumerate(sc.faults) if f.kind == "grip_loss")
        raise ScenarioError(
            loaded.source, f"faults[{i}].kind", f"grip_loss needs an equality named "
            f"'grip_attach' (the grip) in {model_path}",
        )  # fmt: skip
    return RunParts(
        info=run_info(loaded, subject.name),
        scene=scene,
        subject=subject,
        plan=plan,
        law=law,
        sensor=sensor,
        role=role,
        nstep=nstep,
        substeps=substeps,
        sensor_rng=rngs["sensor"],
        object_mass_schedule=trial_schedule(sc, sc.scene.object_mass_kg, dt),
        servo_latency_ticks=round(sc.robot.servo.latency_s / dt),
        max_handle_force_n=sc.safety.max_handle_force_n if sc.robot.present else math.inf,
        faults=faults,
        fault_monitor=type(role) is HumanLeads and (bool(faults) or sc.safety.fault_monitor),
        protocol_events=tuple(
            (k * sc.duration_s, f"trial {k + 1} of {plan.trials} starts", plan.start_m)
            for k in range(plan.trials if plan.trials > 1 else 0)
        ),
    )


@dataclass(frozen=True)
class FollowerLimits:
    """What an outside controller of the follower robot (the Gymnasium environment) needs to
    know of a scenario before it builds a run.

    Attributes:
        control_period_s: The loop's period [s].
        duration_s: The run's length [s].
        damping_range_nspm / stiffness_range_npm: The safety table's impedance bounds.
        soft_limits_m: The set-point's virtual walls [m].
        max_velocity_mps / max_handle_force_n: The envelope's speed and force limits.
        follows: ``None`` when the robot follows a human leader; else why it does not.
    """

    control_period_s: float
    duration_s: float
    damping_range_nspm: tuple[float, float]
    stiffness_range_npm: tuple[float, float]
    soft_limits_m: tuple[float, float]
    max_velocity_mps: float
    max_handle_force_n: float
    follows: str | None


def follower_limits(loaded: LoadedScenario) -> FollowerLimits:
    """The :class:`FollowerLimits` of a scenario."""
    sc = loaded.scenario
    why = None
    if sc.plan.leader != "human":
        why = "the robot leads (plan.leader = 'robot')"
    elif not sc.robot.present:
        why = "no robot (robot.present = false)"
    elif sc.human.partner.model != "none":
        why = "a second human holds the object (human.partner.model)"
    saf = sc.safety
    return FollowerLimits(
        control_period_s=sc.robot.control_period_s,
        duration_s=sc.duration_s,
        damping_range_nspm=(float(saf.damping_range_nspm[0]), float(saf.damping_range_nspm[1])),
        stiffness_range_npm=(
            float(saf.stiffness_range_npm[0]),
            float(saf.stiffness_range_npm[1]),
        ),
        soft_limits_m=(float(saf.soft_limits_m[0]), float(saf.soft_limits_m[1])),
        max_velocity_mps=saf.max_velocity_mps,
        max_handle_force_n=saf.max_handle_force_n,
        follows=why,
    )


def follower_laws(loaded: LoadedScenario) -> dict[str, Any]:
    """Every registered law built from the scenario's ``[robot.impedance.NAME]`` tables
    (defaults where a table is absent): what ``coopcarry play`` switches between."""
    from .impedance import broken_law, registered_laws

    tables = loaded.scenario.robot.impedance.laws  # the built-in laws' tables, validated
    out = {}
    for name in registered_laws():
        if broken_law(name) is not None:
            continue
        try:
            out[name] = law_entry(name).build(tables.get(name))
        except (TypeError, ValueError):  # a plug-in that needs a table the scenario lacks
            continue
    return out


def envelope_of(sc: Scenario, scene: Any) -> SafetyEnvelope:
    """The follower controller's safety envelope of a scenario (``[safety]``) in its scene.

    The approach to a soft wall is shaped by the deceleration the motor can give the robot's
    mass while the human pushes at the handle's limit, ``(F_motor - max_handle_force_n) / M``
    (bundled model: (300 - 140) N / 7.3 kg = 21.8 m/s^2); a handle limit beyond half the
    motor's force counts as half of it (the motor cannot brake against more anyway).
    """
    saf = sc.safety
    lo, hi = saf.soft_limits_m
    f_motor = scene.motor_force_limit_n
    braking = (f_motor - min(saf.max_handle_force_n, 0.5 * f_motor)) / scene.robot_mass_kg
    return SafetyEnvelope(
        braking_mps2=braking,
        soft_limits_m=(lo, hi),
        max_velocity_mps=saf.max_velocity_mps,
        max_handle_force_n=saf.max_handle_force_n,
        max_damping_rate_nspmps=saf.max_damping_rate_nspmps,
        max_stiffness_rate_npmps=saf.max_stiffness_rate_npmps,
        tank=saf.tank.enabled,
        tank_initial_j=saf.tank.initial_energy_j,
        tank_capacity_j=saf.tank.capacity_j,
        damping_range_nspm=(saf.damping_range_nspm[0], saf.damping_range_nspm[1]),
        stiffness_range_npm=(saf.stiffness_range_npm[0], saf.stiffness_range_npm[1]),
    )


def _follower_arm(sc: Scenario, subject: Subject, dt: float, x0: float) -> Any:
    """A follower arm of the ``[human.follower]`` model (Experiment 1's, or the partner's)."""
    from .human import ActiveFollowerArm, FollowerArm

    fol = sc.human.follower
    felt: dict[str, Any] = {
        "onset_velocity_mps": fol.onset_velocity_mps,
        "end_hold_s": fol.end_hold_s,
        "rest_origin_tau_s": fol.rest_origin_tau_s,
        "felt_lowpass_hz": fol.felt_lowpass_hz,
        "start_m": x0,
    }
    if fol.model == "active":
        return ActiveFollowerArm(
            subject=subject,
            dt_s=dt,
            constant_impedance=fol.impedance == "constant",
            tracking_lowpass_hz=fol.tracking_lowpass_hz,
            **felt,
        )
    return FollowerArm(subject=subject, dt_s=dt, **felt)


def _human_like_law(sc: Scenario) -> Any:
    """The schedule a leader expects of a human-like partner (``[human.leader.human_like]``)."""
    from .impedance import ScheduleLaw

    h = sc.human.leader.human_like
    return ScheduleLaw(shape="exponential", c0_nspm=h.c0_nspm, c_inf_nspm=h.c_inf_nspm,
                       k0_npm=h.k0_npm, k_inf_npm=h.k_inf_npm, tau_s=h.tau_s)  # fmt: skip


def _ofc_arm(
    sc: Scenario,
    scene: Any,
    subject: Subject,
    plan: MovementPlan,
    law: Any,
    dt: float,
    nstep: int,
    rng: np.random.Generator,
) -> Any:
    """The optimal-feedback-control leader of a scenario (``human.leader.model = "ofc"``)."""
    from .impedance import uses_rest_state
    from .ofc import TimeCost
    from .ofc_leader import LoadModelLearner, OFCLeaderArm, PartnerBelief, build_segments

    ld = sc.human.leader
    imp, onset = sc.robot.impedance, sc.robot.onset
    thresholds: dict[str, Any] = {
        "force_threshold_n": onset.force_threshold_n,
        "velocity_threshold_mps": onset.velocity_threshold_mps,
        "use_force": onset.mode in ("force", "either", "both"),
        "use_velocity": onset.mode in ("velocity", "either", "both"),
        "need_both": onset.mode == "both",
    }
    rest = (imp.rest.damping_nspm, imp.rest.stiffness_npm)
    if ld.partner_model == "none":
        belief = PartnerBelief("none", sc.scene.object_mass_kg + scene.handle_mass_kg)
    else:
        model_law = _human_like_law(sc) if ld.partner_model == "human_like" else law
        if not uses_rest_state(model_law):
            rest = model_law.damping_stiffness(0.0, 0.0, 0.0, 0.0)

        def at(t_s: float, lw: Any = model_law) -> tuple[float, float]:
            c, k = lw.damping_stiffness(t_s, 0.0, 0.0, 0.0)
            return float(c), float(k)

        belief = PartnerBelief(ld.partner_model, imp.virtual_mass_kg, at,
                               (float(rest[0]), float(rest[1])), sc.robot.end.hold_s,
                               **thresholds)  # fmt: skip
    return OFCLeaderArm(
        subject=subject,
        dt_s=dt,
        segments=build_segments(plan.movements, plan.start_m, nstep * dt),
        partner=belief,
        grip_stiffness_npm=scene.grip_stiffness_npm,
        grip_damping_nspm=scene.grip_damping_nspm,
        control_period_s=ld.control_period_s,
        delay_s=ld.delay_s,
        estimator=ld.estimator,
        rng=rng,
        start_m=plan.start_m,
        time_cost=TimeCost(ld.cost_of_time.weight, ld.cost_of_time.rate_per_s)
        if ld.cost_of_time.weight > 0.0
        else None,
        learner=LoadModelLearner(
            prior_mass_kg=belief.load_mass_kg,
            period_ticks=round(sc.duration_s / dt),
            control_period_s=ld.control_period_s,
            rate=ld.adaptation.rate,
            retention=ld.adaptation.retention,
        )
        if ld.adaptation.model == "load_model"
        else None,
    )


def _perturbation(
    sc: Scenario, plan: MovementPlan, nstep: int, dt: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Position, velocity, acceleration of the robot leader's perturbation (``None``: none)."""
    pert = sc.plan.perturbation
    if pert.kind == "none" or pert.rms_m == 0.0:
        return None
    from .perturbation import perturbation

    t = np.arange(nstep) * dt
    x, v = perturbation(
        t,
        kind=pert.kind,
        rms_m=pert.rms_m,
        band_hz=(pert.band_hz[0], pert.band_hz[1]),
        n_components=pert.n_components,
        window_s=(max(0.0, plan.movements[0].start_time_s - 0.5), float(t[-1])),
        rng=rng,
    )
    return x, v, np.gradient(v, dt)
