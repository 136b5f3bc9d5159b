"""The MJCF scene: compiles, steps without warnings, holds still at zero ctrl, F/T statics."""

import mujoco
import numpy as np
import pytest

from coopcarry.scene import REQUIRED_NAMES, load_scene, warning_count

from ..conftest import MODELS

G = 9.81


@pytest.fixture
def scene():
    return load_scene(
        MODELS / "carry.xml",
        object_mass_kg=2.0,
        hand_mass_kg=1.5,
        grip_stiffness_npm=3000.0,
        grip_damping_nspm=30.0,
    )


def _settle(scene, seconds=1.0):
    m, d = scene.model, scene.data
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)


def test_compiles_and_steps_one_second_without_warnings(scene):
    m = mujoco.MjModel.from_xml_path(str(MODELS / "carry.xml"))
    d = mujoco.MjData(m)
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert warning_count(d) == 0
    assert d.time == pytest.approx(1.0)
    for kind, names in REQUIRED_NAMES.items():
        for name in names:
            assert mujoco.mj_name2id(m, getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}"), name) >= 0


def test_zero_ctrl_holds_carriage_at_zero_and_arm_exerts_no_force(scene):
    _settle(scene)
    d = scene.data
    assert np.all(d.ctrl == 0)
    assert abs(d.qpos[scene.rail_qpos]) < 1e-9 and abs(d.qpos[scene.arm_qpos]) < 1e-9
    f = d.sensordata[scene.ft_force_adr : scene.ft_force_adr + 3]
    t = d.sensordata[scene.ft_torque_adr : scene.ft_torque_adr + 3]
    # Only gravity of the handle: the carriage holds it up with m g along +z.
    assert f == pytest.approx([0.0, 0.0, scene.handle_mass_kg * G], abs=1e-9)
    assert t == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert warning_count(d) == 0


def test_ft_statics_force_at_handle_centre_of_mass(scene):
    m, d = scene.model, scene.data
    handle = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "handle")
    # Push the handle with +10 N along x at its centre of mass, 0.1 m above the sensor site
    # (xfrc_applied is seen by the sensor; qfrc_applied would not be).
    d.xfrc_applied[handle, :3] = [10.0, 0.0, 0.0]
    _settle(scene, 2.0)
    com_height = (
        d.xipos[handle, 2]
        - d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_site"), 2]
    )
    assert com_height == pytest.approx(0.1)
    f = d.sensordata[scene.ft_force_adr : scene.ft_force_adr + 3]
    t = d.sensordata[scene.ft_torque_adr : scene.ft_torque_adr + 3]
    # The carriage must pull back with -10 N and hold gravity; the torque about the site is
    # r x F of the carriage's reaction: (0, 0, 0.1) x (10, 0, 0) applied force -> -1.0 N m on y.
    assert f == pytest.approx([-10.0, 0.0, scene.handle_mass_kg * G], abs=1e-6)
    assert t == pytest.approx([0.0, -1.0, 0.0], abs=1e-6)


def test_ft_statics_hand_pushing_through_the_grip(scene):
    d = scene.data
    d.ctrl[scene.muscle_ctrl] = 10.0  # the arm pushes +10 N; motor holds position 0
    _settle(scene, 2.0)
    f = d.sensordata[scene.ft_force_adr : scene.ft_force_adr + 3]
    t = d.sensordata[scene.ft_torque_adr : scene.ft_torque_adr + 3]
    # The grip point is 0.15 m above the sensor site: torque -1.5 N m about y.
    assert f[0] == pytest.approx(-10.0, abs=1e-6)
    assert t[1] == pytest.approx(-0.15 * 10.0, abs=1e-5)
    # Physical palm compliance: 10 N over 3000 N/m is 3.33 mm of deflection.
    assert d.qpos[scene.grip_qpos] == pytest.approx(-10.0 / 3000.0, rel=1e-3)
    # The stiff servo yields 10 N / kp = 0.05 mm.
    assert d.qpos[scene.rail_qpos] == pytest.approx(10.0 / 2e5, rel=1e-2)


def test_sensor_reads_handle_inertia_in_motion(scene):
    """In motion F_x = m_handle a - f_hand, so the human force is -F_x + m_handle a."""
    m, d = scene.model, scene.data
    errs = []
    for i in range(1500):
        t = i * m.opt.timestep
        d.ctrl[scene.motor_ctrl] = 0.05 * np.sin(2 * np.pi * 1.5 * t)
        d.ctrl[scene.motor_ctrl + 1] = 0.05 * 2 * np.pi * 1.5 * np.cos(2 * np.pi * 1.5 * t)
        d.ctrl[scene.muscle_ctrl] = 3.0
        mujoco.mj_step(m, d)
        # Independent truth: the constraint force the grip applies to the handle (efc forces
        # mapped to the rail dof) is the hand's force on the handle.
        f_hand = -d.sensordata[scene.ft_force_adr] + scene.handle_mass_kg * d.qacc[scene.rail_qvel]
        qfrc_grip = np.zeros(m.nv)
        mujoco.mj_mulJacTVec(m, d, qfrc_grip, d.efc_force)
        errs.append((f_hand, f_hand - qfrc_grip[scene.rail_qvel]))
    f_hand, err = np.array(errs).T
    assert np.max(np.abs(f_hand)) > 1.0  # the check is not 0 == 0
    assert np.max(np.abs(err)) < 1e-8
