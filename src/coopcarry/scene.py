"""The MuJoCo scene: load ``models/carry.xml``, apply scenario values, resolve ids once.

Only this module, :mod:`coopcarry.simulation` and :mod:`coopcarry.recording` touch MuJoCo or
Rerun.  Names resolved here are the public MJCF contract (docs/design.md, section 7).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ._resources import models_dir
from .errors import SceneError

#: MJCF names the testbed relies on, by element kind.
REQUIRED_NAMES: dict[str, tuple[str, ...]] = {
    "joint": ("rail", "arm", "grip"),
    "body": ("carriage", "handle", "hand", "palm", "object"),
    "actuator": ("motor", "muscle"),
    "site": ("ft_site", "grip_site"),
    "sensor": ("ft_force", "ft_torque"),
}

_OBJ = {
    "joint": mujoco.mjtObj.mjOBJ_JOINT,
    "body": mujoco.mjtObj.mjOBJ_BODY,
    "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "site": mujoco.mjtObj.mjOBJ_SITE,
    "sensor": mujoco.mjtObj.mjOBJ_SENSOR,
}


@dataclass
class Scene:
    """A compiled scene with the addresses the loop needs.

    Attributes:
        model / data: MuJoCo model and data.
        rail_qpos / rail_qvel: Address of the carriage position [m] / velocity [m/s].
        arm_qpos / arm_qvel: Address of the hand position [m] / velocity [m/s].
        grip_qpos / grip_qvel: Address of the palm deflection relative to the hand [m] / its
            rate [m/s].
        grip_stiffness_npm / grip_damping_nspm: The palm compliance (joint ``grip``): the force
            the human feels at the hand is ``-(k q + c q')`` of its deflection ``q`` [N].
        motor_ctrl: First of the motor's two ctrl slots (``[x_des, v_des]``).
        muscle_ctrl: ctrl slot of the human's net muscle force [N].
        motor_actuator: Actuator id of the motor (for ``actuator_force``).
        ft_force_adr / ft_torque_adr: sensordata address of the 3 force / 3 torque axes.
        handle_mass_kg: Mass of the sensor's child subtree (the handle) [kg].
        hand_mass_kg: Mass of the hand plus palm [kg] (the arm's effective mass).
        rail_range_m: Travel limits of the carriage [m].
        motor_force_limit_n: Motor force limit [N].
        site_rotation: Rotation of ``ft_site`` in the world, shape ``(3, 3)`` (site -> world).
        grip_equality: Index of the equality ``grip_attach`` holding the palm to the handle
            (-1: none; the grip cannot be lost).
        grip_lever_axis / grip_lever_m: Unit axis (site frame) and length [m] of the grip's
            lever about the sensor, ``r_grip x u``: a grip force ``f`` along the motion axis
            ``u`` gives the torque ``f r_grip x u``.
        handle_com_lever_m: The handle's centre of mass on the same lever,
            ``(r_com x u) . axis`` [m].
        robot_mass_kg: Mass moved by the motor: carriage, object and handle [kg].
        motor_kp_npm / motor_kv_nspm: The position servo's stiffness [N/m] and damping
            [N s/m] (the robot's impedance while it leads).
        object_body: Body id of the carried object (its mass may change between trials).
        motor_implicit_kv_nspm: The servo's velocity gain as the integrator applies it
            implicitly (``implicit`` and ``implicitfast``; 0 for ``Euler`` and ``RK4``): the
            force it applies over a step is ``actuator_force - kv dv`` [N s/m].
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    rail_qpos: int
    rail_qvel: int
    arm_qpos: int
    arm_qvel: int
    grip_qpos: int
    grip_qvel: int
    grip_stiffness_npm: float
    grip_damping_nspm: float
    motor_ctrl: int
    muscle_ctrl: int
    motor_actuator: int
    ft_force_adr: int
    ft_torque_adr: int
    handle_mass_kg: float
    hand_mass_kg: float
    rail_range_m: tuple[float, float]
    motor_force_limit_n: float
    site_rotation: np.ndarray
    robot_mass_kg: float
    motor_kp_npm: float
    motor_kv_nspm: float
    object_body: int = -1
    motor_implicit_kv_nspm: float = 0.0
    grip_equality: int = -1
    grip_lever_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    grip_lever_m: float = 0.0
    handle_com_lever_m: float = 0.0

    @property
    def timestep_s(self) -> float:
        """Physics time step [s]."""
        return float(self.model.opt.timestep)


#: MuJoCo's parser and compiler run one at a time in this process: sweeps build their batches in
#: threads (:mod:`coopcarry.sweep`), and the compiler is not documented as thread-safe.
COMPILE_LOCK = threading.Lock()


def resolve_model_path(name: str, *, relative_to: Path | None = None) -> Path:
    """Find an MJCF file: absolute, next to the scenario file, or among the bundled models."""
    p = Path(name)
    if p.is_absolute():
        return p
    if relative_to is not None and (relative_to / p).is_file():
        return relative_to / p
    return models_dir() / p


def scene_spec(
    path: Path,
    *,
    object_mass_kg: float,
    hand_mass_kg: float,
    grip_stiffness_npm: float,
    grip_damping_nspm: float,
    robot_present: bool = True,
    carriage_massless: bool = False,
    rail_coulomb_n: float = 0.0,
    rail_viscous_nspm: float = 0.0,
) -> mujoco.MjSpec:
    """The scene's MJCF as an ``MjSpec`` with the scenario's masses and grip applied.

    Args:
        path: MJCF file.
        object_mass_kg: Mass of the carried object body ``object`` [kg].
        hand_mass_kg: Effective mass of the hand (geom ``hand_geom``) [kg].
        grip_stiffness_npm: Palm compliance stiffness (joint ``grip``) [N/m].
        grip_damping_nspm: Palm compliance damping (joint ``grip``) [N s/m].
        robot_present: ``False``: no robot (the human-alone reference): the carriage geom gets
            no mass and the motor no gains, so the object (and handle) is a free body on the
            rail.
        carriage_massless: The carriage geom gets no mass, the motor keeps its gains: the motor
            renders a second human's hand holding the object (``human.partner``).
        rail_coulomb_n / rail_viscous_nspm: Friction of the rail (joint ``rail``'s
            ``frictionloss`` [N] and ``damping`` [N s/m]); 0 keeps the file's values.

    Raises:
        SceneError: The file does not load or lacks a name it needs.
    """
    try:
        with COMPILE_LOCK:
            spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser's message
        raise SceneError(f"{path}: cannot load MJCF: {exc}") from None
    for geom, mass in (("object_geom", object_mass_kg), ("hand_geom", hand_mass_kg)):
        g = spec.geom(geom)
        if g is None:
            raise SceneError(f"{path}: geom {geom!r} missing (needed to set its mass)")
        g.mass = float(mass)
    if carriage_massless and robot_present:
        carriage = spec.geom("carriage_geom")
        if carriage is None:
            raise SceneError(f"{path}: geom 'carriage_geom' is needed")
        carriage.mass = 0.0
    if not robot_present:
        carriage, motor = spec.geom("carriage_geom"), spec.actuator("motor")
        if carriage is None or motor is None:
            raise SceneError(f"{path}: geom 'carriage_geom' and actuator 'motor' are needed")
        carriage.mass = 0.0
        motor.gainprm = np.zeros_like(np.asarray(motor.gainprm))
        motor.biasprm = np.zeros_like(np.asarray(motor.biasprm))
    if rail_coulomb_n > 0.0 or rail_viscous_nspm > 0.0:
        rail = spec.joint("rail")
        if rail is None:
            raise SceneError(f"{path}: joint 'rail' missing")
        if rail_coulomb_n > 0.0:
            rail.frictionloss = float(rail_coulomb_n)
        if rail_viscous_nspm > 0.0:
            rail.damping = np.array([rail_viscous_nspm, 0.0, 0.0])
    grip = spec.joint("grip")
    if grip is None:
        raise SceneError(f"{path}: joint 'grip' missing")
    grip.stiffness = np.array([grip_stiffness_npm, 0.0, 0.0])
    grip.damping = np.array([grip_damping_nspm, 0.0, 0.0])
    return spec


def load_scene(path: Path, **values: Any) -> Scene:
    """Compile the scene with the scenario's values (:func:`scene_spec`), resolve every address.

    Raises:
        SceneError: The file does not compile or lacks a required name.
    """
    spec = scene_spec(path, **values)
    try:
        with COMPILE_LOCK:
            model = spec.compile()
    except Exception as exc:
        raise SceneError(f"{path}: does not compile: {exc}") from None
    return resolve(model, mujoco.MjData(model), source=str(path))


def combine_scenes(specs: list[mujoco.MjSpec], *, source: str) -> list[Scene]:
    """Compile ``N`` carry scenes into one model, one copy each, and resolve each copy.

    Copy 0 is the first spec itself (its options hold for the whole model); copy ``i > 0`` is
    attached at the world origin with the name prefix ``b<i>/``.  The copies have no contacts
    and no constraint between them, so each is its own constraint island; with the scene's
    sparse Jacobians and no solver warm start, each copy steps bit-identically to the same
    scene alone (tested).  Keyframes are dropped (a copy's would not fit the whole model).

    Returns:
        One :class:`Scene` per copy, all on the same model and data.
    """
    parent = specs[0]
    try:
        with COMPILE_LOCK:
            for spec in specs:
                for key in list(spec.keys):
                    spec.delete(key)
            for i, spec in enumerate(specs[1:], start=1):
                parent.attach(spec, prefix=f"b{i}/", frame=parent.worldbody.add_frame())
            model = parent.compile()
    except Exception as exc:
        raise SceneError(f"{source}: the combined model does not compile: {exc}") from None
    data = mujoco.MjData(model)
    return [
        resolve(model, data, source=source, prefix="" if i == 0 else f"b{i}/")
        for i in range(len(specs))
    ]


def resolve(model: mujoco.MjModel, data: mujoco.MjData, *, source: str, prefix: str = "") -> Scene:
    """The :class:`Scene` of the carry whose names start with ``prefix`` in ``model``.

    Raises:
        SceneError: A required name is missing or wired differently.
    """
    path = source
    ids: dict[tuple[str, str], int] = {}
    for kind, names in REQUIRED_NAMES.items():
        for name in names:
            i = mujoco.mj_name2id(model, _OBJ[kind], prefix + name)
            if i < 0:
                raise SceneError(f"{path}: {kind} {name!r} missing (required: {', '.join(names)})")
            ids[kind, name] = i

    def qpos(j: str) -> int:
        return int(model.jnt_qposadr[ids["joint", j]])

    def qvel(j: str) -> int:
        return int(model.jnt_dofadr[ids["joint", j]])

    motor = ids["actuator", "motor"]
    if model.actuator_trnid[motor, 0] != ids["joint", "rail"]:
        raise SceneError(f"{path}: actuator 'motor' must act on joint 'rail'")
    if model.sensor_objid[ids["sensor", "ft_force"]] != ids["site", "ft_site"]:
        raise SceneError(f"{path}: sensor 'ft_force' must be at site 'ft_site'")
    handle = ids["body", "handle"]
    hand, palm = ids["body", "hand"], ids["body", "palm"]
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    rng = model.jnt_range[ids["joint", "rail"]]
    site, grip_site = ids["site", "ft_site"], ids["site", "grip_site"]
    rot = data.site_xmat[site].reshape(3, 3)
    u = rot[0]  # world x in the site frame
    lever = np.cross(rot.T @ (data.site_xpos[grip_site] - data.site_xpos[site]), u)
    lever_m = float(np.linalg.norm(lever))
    axis = lever / lever_m if lever_m > 0 else np.array([0.0, 1.0, 0.0])
    com = np.cross(rot.T @ (data.subtree_com[handle] - data.site_xpos[site]), u)
    grip_eq = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "grip_attach")
    return Scene(
        model=model,
        data=data,
        rail_qpos=qpos("rail"),
        rail_qvel=qvel("rail"),
        arm_qpos=qpos("arm"),
        arm_qvel=qvel("arm"),
        grip_qpos=qpos("grip"),
        grip_qvel=qvel("grip"),
        grip_stiffness_npm=float(model.jnt_stiffness[ids["joint", "grip"]]),
        grip_damping_nspm=float(model.dof_damping[qvel("grip")]),
        motor_ctrl=int(model.actuator_ctrladr[motor]),
        muscle_ctrl=int(model.actuator_ctrladr[ids["actuator", "muscle"]]),
        motor_actuator=motor,
        ft_force_adr=int(model.sensor_adr[ids["sensor", "ft_force"]]),
        ft_torque_adr=int(model.sensor_adr[ids["sensor", "ft_torque"]]),
        handle_mass_kg=float(model.body_subtreemass[handle]),
        hand_mass_kg=float(model.body_mass[hand] + model.body_mass[palm]),
        rail_range_m=(float(rng[0]), float(rng[1])),
        motor_force_limit_n=float(np.max(np.abs(model.actuator_forcerange[motor]))),
        site_rotation=data.site_xmat[ids["site", "ft_site"]].reshape(3, 3).copy(),
        robot_mass_kg=float(model.body_subtreemass[ids["body", "carriage"]]),
        # pid actuator: force = kp (x_des - x) + kv (v_des - v), stored as -biasprm[1:3].
        motor_kp_npm=float(-model.actuator_biasprm[motor, 1]),
        motor_kv_nspm=float(-model.actuator_biasprm[motor, 2]),
        object_body=ids["body", "object"],
        motor_implicit_kv_nspm=float(-model.actuator_biasprm[motor, 2])
        if model.opt.integrator
        in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        else 0.0,
        grip_equality=int(grip_eq),
        grip_lever_axis=(float(axis[0]), float(axis[1]), float(axis[2])),
        grip_lever_m=lever_m,
        handle_com_lever_m=float(com @ axis),
    )


def warning_count(data: mujoco.MjData) -> int:
    """Total number of MuJoCo warnings raised so far in ``data``."""
    return int(sum(w.number for w in data.warning))


_WARNINGS = [w for w in mujoco.mjtWarning.__members__ if w != "mjNWARNING"]


def warned_names(data: mujoco.MjData) -> str:
    """Names of the MuJoCo warnings raised so far in ``data`` (for fault messages)."""
    names = [w for w, wd in zip(_WARNINGS, data.warning, strict=False) if wd.number > 0]
    return ", ".join(names) if names else "no warning recorded"
