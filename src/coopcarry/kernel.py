"""A compiled tick loop (numba) for the built-in roles, laws and sensor: the same arithmetic as the
Python loop, without the interpreter.

The Python loop (:mod:`coopcarry.simulation`, :mod:`coopcarry.roles`) is the definition; this
module repeats it line by line in ``numba.njit`` functions and calls MuJoCo's ``mj_step``
through its C entry point, so a block of ticks runs without returning to Python.  The tests hold
the two to the same records, bit for bit.  It covers the experiments' built-in parts only:

* **human leads**: the equilibrium-point leader arm and the follower controller (Fig. 15 state
  machine, RK4 admittance) with a ``constant`` law or a ``proposed``/``arbitrary`` schedule of any
  shape;
* **robot leads**: the motor following its set-points and the passive follower arm.

Anything else (a plug-in law, a subclassed law or role) runs in Python.  Compiling costs about
3 s once (cached on disk beside :mod:`coopcarry._jit`), and each process pays about 0.7 s to
import numba and load the cached code, so the loop uses it only where it pays: runs of at least
:data:`AUTO_MIN_TICKS` ticks, or when asked (``COOPCARRY_KERNEL=compiled``; ``python`` turns it
off everywhere).
"""

from __future__ import annotations

import ctypes
import glob
import os
import re
from typing import Any

import numpy as np

from .roles import ROLE_COLUMNS

#: Runs with at least this many ticks use the compiled loop when it is available (``auto``):
#: importing numba and loading the compiled code from its cache cost about 0.7 s per process
#: (measured), which the compiled loop wins back at about 4 us per tick after ~175 000 ticks.
AUTO_MIN_TICKS = 200_000

#: Transition codes the kernels log, and the words the Python roles log for them.
_EVENTS = {
    0: "onset",
    1: "rest",
    2: "human felt onset",
    3: "human schedule clock started",
    4: "human back at rest",
}

#: Outcome codes of a block.
OK, BAD_SETPOINT, DIVERGED, RESET = 0, 1, 2, 3

_MESSAGES = {
    BAD_SETPOINT: "FloatingPointError: non-finite or huge motor set-point or force (unstable?)",
    DIVERGED: "FloatingPointError: the simulation diverged (carriage or hand beyond 10 m) "
    "(unstable?)",
    RESET: "FloatingPointError: MuJoCo reset the simulation ({warnings}) (unstable?)",
}


def mode() -> str:
    """``auto`` (default), ``compiled`` or ``python``, from ``COOPCARRY_KERNEL``."""
    value = os.environ.get("COOPCARRY_KERNEL", "auto").strip().lower()
    return value if value in ("auto", "compiled", "python") else "auto"


def wanted(nstep: int) -> bool:
    """Whether a run of ``nstep`` ticks should use the compiled loop (before checking support)."""
    m = mode()
    return m == "compiled" or (m == "auto" and nstep >= AUTO_MIN_TICKS)


# ---------------------------------------------------------------------------------------------
# MuJoCo from compiled code: mj_step's C entry point and a view on mjData.time
# ---------------------------------------------------------------------------------------------


def _ctype(spec: str) -> Any:
    from mujoco.introspect import structs

    base_types = {
        "mjtSize": ctypes.c_int64,
        "int": ctypes.c_int,
        "size_t": ctypes.c_size_t,
        "uintptr_t": ctypes.c_size_t,
        "mjtBool": ctypes.c_ubyte,
        "mjtNum": ctypes.c_double,
    }
    m = re.fullmatch(r"(\w+)(?: \[(\d+)\])?", spec)
    if m is None:
        raise TypeError(spec)
    base, count = m.group(1), m.group(2)
    if base in base_types:
        ct: Any = base_types[base]
    else:
        st = structs.STRUCTS[base]
        ct = type(
            base,
            (ctypes.Structure,),
            {"_fields_": [(f.name, _ctype(str(f.type))) for f in st.fields]},
        )
    return ct * int(count) if count else ct


_TIME_OFFSET: int | None = None


def time_view(data: Any) -> np.ndarray:
    """A float64 array of shape ``(1,)`` on ``data.time`` (its C field), checked before use."""
    global _TIME_OFFSET
    if _TIME_OFFSET is None:
        from mujoco.introspect import structs

        fields = []
        for f in structs.STRUCTS["mjData"].fields:
            fields.append((f.name, _ctype(str(f.type))))
            if f.name == "time":
                break
        layout = type("mjDataHead", (ctypes.Structure,), {"_fields_": fields})
        _TIME_OFFSET = int(layout.time.offset)  # type: ignore[attr-defined]
    view = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(data._address + _TIME_OFFSET))
    saved = data.time
    for probe in (12345.678, -0.5):
        data.time = probe
        if view[0] != probe:
            data.time = saved
            raise RuntimeError("mjData.time is not where the layout says")
    data.time = saved
    return view


def _mj_step_address() -> int:
    import mujoco

    libs = glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))
    libs += glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*.dylib"))
    if not libs:
        raise RuntimeError("libmujoco not found next to the mujoco package")
    lib = ctypes.CDLL(libs[0])
    return int(ctypes.cast(lib.mj_step, ctypes.c_void_p).value or 0)


# ---------------------------------------------------------------------------------------------
# The compiled loops
# ---------------------------------------------------------------------------------------------

_KERNELS: dict[str, Any] = {}


def _build() -> dict[str, Any]:
    """The compiled block kernels (compiled once, then loaded from numba's on-disk cache)."""
    if not _KERNELS:
        from . import _jit

        _KERNELS["human_leads"] = _jit.human_leads_block
        _KERNELS["robot_leads"] = _jit.robot_leads_block
    return _KERNELS


def supported(parts: Any) -> bool:
    """Whether the compiled loop covers these parts (built-in role, law, arm; exact classes)."""
    from .controller import FollowerController
    from .human import FollowerArm, LeaderArm
    from .impedance import ConstantLaw, ScheduleLaw
    from .roles import HumanLeads, RobotLeads

    role = parts.role
    if type(role) is RobotLeads:
        arm = role.arm
        sched = arm.schedule
        return (
            type(arm) is FollowerArm and type(sched) is ScheduleLaw and sched.shape == "exponential"
        )
    if type(role) is not HumanLeads:
        return False
    ctl = role.controller
    if type(ctl) is not FollowerController or type(role.arm) is not LeaderArm:
        return False
    if type(ctl.rest) is not ConstantLaw or type(ctl.law) not in (ConstantLaw, ScheduleLaw):
        return False
    return True


class HumanLeadsKernel:
    """Runs the blocks of a :class:`~coopcarry.roles.HumanLeads` role in compiled code.

    The Python role supplies the parameters, its per-block inputs and keeps the events; its
    controller and arm objects are not stepped.
    """

    def __init__(self, parts: Any) -> None:
        from .impedance import ConstantLaw

        self._shell(parts)
        self.kernel = _build()["human_leads"]
        role = parts.role
        ctl = role.controller
        r = ctl.rule
        self.ctl = np.array(
            [float(ctl._use_f), float(ctl._use_v), float(ctl._need_both), r.force_threshold_n,
             r.velocity_threshold_mps, r.end_velocity_mps, r.end_force_n, float(ctl._end_ticks),
             r.min_duration_s, ctl.adm.dt_s, ctl.adm.mass_kg]
        )  # fmt: skip
        law = ctl.law
        self.law_kind = 0
        self.law_p = np.zeros(6)
        self.tab = (np.zeros(2), np.zeros(2), np.zeros(2))
        if type(law) is not ConstantLaw:
            self.law_kind = {"exponential": 0, "linear": 1, "table": 2}[law.shape]
            self.law_p = np.array(
                [law.c0_nspm, law.c_inf_nspm, law.k0_npm, law.k_inf_npm, law.tau_s, law.ramp_s]
            )
            if law.shape == "table":
                self.tab = (
                    np.array(law.time_s, dtype=float),
                    np.array(law.damping_nspm, dtype=float),
                    np.array(law.stiffness_npm, dtype=float),
                )
        rest = ctl._rest_const
        move = ctl._move_const
        self.rest_ck = np.array([1.0, *rest] if rest is not None else [0.0, 0.0, 0.0])
        self.move_ck = np.array([1.0, *move] if move is not None else [0.0, 0.0, 0.0])
        a = role.arm
        self.arm = np.array([a.k, a.c, a.f_max, a.alpha])
        adm = ctl.adm
        self.adm = np.array([adm.x_m, adm.v_mps, adm.a_mps2, adm.origin_m])
        self.state[3] = float(ctl.state)
        self.state[6], self.state[7] = ctl.damping_nspm, ctl.stiffness_npm

    def _shell(self, parts: Any) -> None:
        """What both roles' loops share: MuJoCo pointers and views, indices, the sensor."""
        self.parts = parts
        sce, sensor = parts.scene, parts.sensor
        m, d = sce.model, sce.data
        self.m_ptr, self.d_ptr = int(m._address), int(d._address)
        self.step_ptr = _mj_step_address()
        self.views = (d.qpos, d.qvel, d.qacc, d.ctrl, d.sensordata, d.actuator_force, time_view(d))
        self.ix = np.array(
            [sce.rail_qpos, sce.rail_qvel, sce.arm_qpos, sce.arm_qvel, sce.motor_ctrl,
             sce.muscle_ctrl, sce.motor_actuator, sce.ft_force_adr, sce.ft_torque_adr,
             parts.substeps],
            dtype=np.int64,
        )  # fmt: skip
        dt = parts.info.control_period_s
        alpha = sensor.alpha
        u0, u1, u2 = sensor.axis_site
        self.sen = np.array(
            [u0, u1, u2, sensor.bias_n, alpha, 1.0 if alpha == 1.0 else 0.0,
             sensor.handle_mass_compensation_kg, dt - 0.25 * sce.timestep_s]
        )  # fmt: skip
        self.state = np.zeros(10)

    def start(self, f_meas: float) -> None:
        """The reading of the initial state (the low-pass starts settled on it)."""
        self.state[0] = f_meas
        self.state[1] = f_meas

    def run_block(
        self, i0: int, i1: int, t_block: np.ndarray, noise_ax: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray], int, int]:
        """Step ticks ``i0 <= i < i1``: loop rows, role columns, ticks done and outcome code."""
        n = i1 - i0
        rows = np.empty((n, 16))
        rcols = np.full((n, len(ROLE_COLUMNS)), np.nan)  # columns a role does not fill stay NaN
        events = np.empty((3 * n + 3, 3))  # at most three transitions per tick
        self.state[9] = 0.0
        done, code = self.kernel(
            self.step_ptr, self.m_ptr, self.d_ptr, *self.views, self.ix, self.sen, t_block,
            noise_ax, *self._role_args(self.parts.role.inputs(i0, i1)), self.state, rows,
            rcols, events,
        )  # fmt: skip
        log = self._events()
        for e in events[: int(self.state[9])]:
            log.append((float(e[0]), _EVENTS[int(e[1])], float(e[2])))
        cols = {name: rcols[:done, j] for j, name in enumerate(ROLE_COLUMNS)}
        return rows[:done], cols, int(done), int(code)

    def _role_args(self, inputs: dict[str, np.ndarray]) -> tuple[Any, ...]:
        """The role's part of the kernel's arguments, with the block's inputs."""
        return (
            inputs["x_eq"], inputs["v_eq"], inputs["f_ff"], inputs["noise"], self.ctl,
            self.law_kind, self.law_p, *self.tab, self.rest_ck, self.move_ck, self.arm,
            self.adm,
        )  # fmt: skip

    def _events(self) -> list[tuple[float, str, float]]:
        """Where the role keeps its transitions."""
        return self.parts.role.controller.events

    @staticmethod
    def message(code: int, warnings: str) -> str:
        """The fault text of an outcome code (the Python loop's words)."""
        return _MESSAGES[code].format(warnings=warnings)


class RobotLeadsKernel(HumanLeadsKernel):
    """Runs the blocks of a :class:`~coopcarry.roles.RobotLeads` role in compiled code."""

    def __init__(self, parts: Any) -> None:
        self._shell(parts)
        self.kernel = _build()["robot_leads"]
        role = parts.role
        a = role.arm
        sc = a.schedule
        self.fol = np.array(
            [a.v_on, float(a.end_ticks), a.origin_alpha, a.felt_alpha, a.delay_s, a.f_max,
             a.rest_c, a.rest_k, role._c, role._k]
        )  # fmt: skip
        self.sched = np.array([sc.c0_nspm, sc.c_inf_nspm, sc.k0_npm, sc.k_inf_npm, sc.tau_s])
        self.fs = np.array([a._v1, a._v2, float(a.state), a.x_start_m, a.t_mark_s, float(a._quiet)])

    def _role_args(self, inputs: dict[str, np.ndarray]) -> tuple[Any, ...]:
        return (
            inputs["x"], inputs["v"], inputs["a"], inputs["noise"], self.fol, self.sched,
            self.fs,
        )  # fmt: skip

    def _events(self) -> list[tuple[float, str, float]]:
        return self.parts.role.arm.events


def kernel_for(parts: Any) -> HumanLeadsKernel | None:
    """The compiled loop for these parts, or ``None`` (not wanted, not covered, no numba)."""
    from .roles import RobotLeads

    if not wanted(parts.nstep) or not supported(parts):
        return None
    try:
        kernel = (
            RobotLeadsKernel(parts) if type(parts.role) is RobotLeads else HumanLeadsKernel(parts)
        )
        # Compile (or load) now, with this run's argument types, on zero ticks: a failure shows
        # here, before the loop, and the run falls back to Python.
        kernel.run_block(0, 0, np.zeros(0), np.zeros(0))
    except ImportError:  # numba not installed: the Python loop
        return None
    except Exception as exc:  # a compiler or layout problem: say so once, run in Python
        import warnings

        warnings.warn(
            f"coopcarry: the compiled loop is unavailable ({type(exc).__name__}: {exc}); "
            "running the Python loop",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    return kernel


__all__ = ["AUTO_MIN_TICKS", "HumanLeadsKernel", "kernel_for", "mode", "supported", "wanted"]
