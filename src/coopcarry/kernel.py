"""A compiled tick loop (numba) for the built-in roles, laws and sensor: the same arithmetic as the
Python loop, without the interpreter.

The Python loop (:mod:`coopcarry.simulation`, :mod:`coopcarry.roles`) is the definition; this
module repeats it line by line in ``numba.njit`` functions and calls MuJoCo's ``mj_step``
through its C entry point, so a block of ticks runs without returning to Python.  The tests hold
the two to the same records, bit for bit.  It covers the experiments' built-in parts only:

* **human leads**: the equilibrium-point leader arm and the follower controller (Fig. 15 state
  machine, RK4 admittance) with a ``constant`` law, a ``proposed``/``arbitrary`` schedule of any
  shape or one of the comparison laws (:mod:`coopcarry.comparison_laws`);
* **robot leads**: the motor following its set-points and the passive follower arm.

The same kernels step ``N`` carries in one model for sweeps (:class:`BatchKernel`,
:mod:`coopcarry.batch`); a run alone is a batch of one (:class:`SingleKernel`).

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
#: importing numba and loading the compiled code from its cache cost 1.2-1.6 s per process, which
#: the compiled loop wins back at 40 us per tick (measured 2026-12-24: a whole ``coopcarry run``
#: breaks even at about 60 000 ticks; 200 000 keeps every run that uses it well past that).
AUTO_MIN_TICKS = 200_000

#: Transition codes the kernels log, and the words the Python roles log for them.
_EVENTS = {
    0: "onset",
    1: "rest",
    2: "human felt onset",
    3: "human schedule clock started",
    4: "human back at rest",
    5: "human model clock started",
}
#: Event codes the human kernel logs for the leader arm (the others are the controller's).
_ARM_EVENTS = (5,)

#: The role inputs each kernel takes, per block (``Role.inputs``).
_INPUTS = {"human": ("x_eq", "v_eq", "f_ff", "noise"), "robot": ("x", "v", "a", "noise")}

#: Outcome codes of a block.
OK, BAD_SETPOINT, DIVERGED, RESET, PROTECTIVE_STOP = 0, 1, 2, 3, 4

_MESSAGES = {
    BAD_SETPOINT: "FloatingPointError: non-finite or huge motor set-point or force (unstable?)",
    DIVERGED: "FloatingPointError: the simulation diverged (carriage or hand beyond 10 m) "
    "(unstable?)",
    RESET: "FloatingPointError: MuJoCo reset the simulation ({warnings}) (unstable?)",
    PROTECTIVE_STOP: "{protective_stop}",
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

        _KERNELS["human"] = _jit.human_leads_batch
        _KERNELS["robot"] = _jit.robot_leads_batch
    return _KERNELS


def supported(parts: Any) -> bool:
    """Whether the compiled loop covers these parts (built-in role, law, arm; exact classes)."""
    from .comparison_laws import COMPARISON_LAWS
    from .controller import FollowerController
    from .human import FollowerArm, LeaderArm
    from .impedance import ConstantLaw, ScheduleLaw
    from .roles import HumanLeads, RobotLeads

    role = parts.role
    if parts.servo_latency_ticks:
        return False  # the set-point delay line runs in Python
    if parts.faults or parts.fault_monitor:
        return False  # injected faults and the fault monitor run in Python
    if type(role) is RobotLeads:
        arm = role.arm
        if type(arm) is not FollowerArm:  # e.g. the active follower: its own arm, in Python
            return False
        sched = arm.schedule
        return type(sched) is ScheduleLaw and sched.shape == "exponential"
    if type(role) is not HumanLeads:
        return False
    ctl = role.controller
    if type(ctl) is not FollowerController or type(role.arm) is not LeaderArm:
        return False
    if ctl.envelope.rate_limited:
        return False  # the impedance rate limit runs in Python
    if role.arm.learner is not None:
        return False  # learning from trial to trial runs in Python
    if role.arm.partner is not None and role.arm.partner.law is not ctl.law:
        return False  # the kernel models the partner with the controller's own law
    if type(ctl.rest) is not ConstantLaw:
        return False
    return type(ctl.law) in (ConstantLaw, ScheduleLaw, *COMPARISON_LAWS.values())


def role_kind(parts: Any) -> str:
    """``"human"`` or ``"robot"``: which compiled kernel runs these parts."""
    from .roles import RobotLeads

    return "robot" if type(parts.role) is RobotLeads else "human"


def _law_code(law: Any) -> tuple[int, list[float]]:
    """The compiled loop's kind code and parameters of a supported law (:func:`_jit.law_at`)."""
    from .comparison_laws import DampingDecayLaw, IntentionDampingLaw, VelocitySwitchedLaw
    from .impedance import ConstantLaw, ScheduleLaw

    if type(law) is ConstantLaw:  # the controller passes its values; the leader's model uses it
        c, k = law.damping_stiffness(0.0, 0.0, 0.0, 0.0)
        return 5, [float(c), float(k)]
    if type(law) is ScheduleLaw:
        kind = {"exponential": 0, "linear": 1, "table": 2}[law.shape]
        return kind, [law.c0_nspm, law.c_inf_nspm, law.k0_npm, law.k_inf_npm, law.tau_s,
                      law.ramp_s]  # fmt: skip
    if type(law) is DampingDecayLaw:
        return 0, [law.c0_nspm, law.c_inf_nspm, 0.0, 0.0, law.tau_s, 1.0]
    if type(law) is VelocitySwitchedLaw:
        return 3, [law.low_damping_nspm, law.high_damping_nspm, law.switch_speed_mps]
    if type(law) is IntentionDampingLaw:
        return 4, [law.nominal_damping_nspm, law.gain_spm, law.min_damping_nspm,
                   law.max_damping_nspm]  # fmt: skip
    raise TypeError(f"the compiled loop does not cover {type(law).__name__}")


def protective_stop_message(limit_n: float) -> str:
    """The fault text of a protective stop on the handle force limit ``limit_n`` [N]."""
    return f"protective stop: |handle force| above safety.max_handle_force_n = {limit_n:g} N"


def _safety_row(parts: Any) -> list[float]:
    """A copy's safety parameters (:func:`_jit.human_leads_batch`'s ``saf``)."""
    role = parts.role
    ctl = getattr(role, "controller", None)
    if ctl is None:  # robot leads: only the handle force limit applies
        return [-np.inf, np.inf, np.inf, parts.max_handle_force_n, 0.0, 0.0, np.inf,
                0.0, np.inf, 0.0, np.inf]  # fmt: skip
    env = ctl.envelope
    lo, hi = env.soft_limits_m
    (c_lo, c_hi), (k_lo, k_hi) = env.damping_range_nspm, env.stiffness_range_npm
    return [lo, hi, env.max_velocity_mps, parts.max_handle_force_n, float(ctl.tank is not None),
            env.tank_capacity_j, ctl._two_a, c_lo, c_hi, k_lo, k_hi]  # fmt: skip


class BatchKernel:
    """Runs the blocks of ``N >= 1`` carries of one role kind in compiled code, in one model.

    ``N = 1`` with the run's own scene is a run alone; ``N > 1`` takes one
    :class:`~coopcarry.scene.Scene` per copy, all views on one combined model
    (:func:`coopcarry.scene.combine_scenes`).  The Python roles supply the parameters and their
    per-block inputs and keep the events; their controller and arm objects are not stepped.

    Args:
        parts: The copies' parts (:func:`coopcarry.assembly.assemble`), all of one role kind,
            control period and substep count.
        scenes: Each copy's scene on the shared model (default: each part's own; then ``N``
            must be 1).
    """

    def __init__(self, parts: list[Any], scenes: list[Any] | None = None) -> None:
        self.parts = parts
        self.scenes = scenes if scenes is not None else [p.scene for p in parts]
        kinds = {role_kind(p) for p in parts}
        if len(kinds) != 1 or len(self.scenes) != len(parts):
            raise ValueError("a batch holds copies of one role kind, one scene each")
        self.kind = kinds.pop()
        self.kernel = _build()[self.kind]
        sce0 = self.scenes[0]
        m, d = sce0.model, sce0.data
        if any(s.model is not m for s in self.scenes):
            raise ValueError("the copies of a batch share one model")
        self.m_ptr, self.d_ptr = int(m._address), int(d._address)
        self.step_ptr = _mj_step_address()
        self.views = (d.qpos, d.qvel, d.qacc, d.ctrl, d.sensordata, d.actuator_force, time_view(d))
        periods = {p.info.control_period_s for p in parts}
        subs = {p.substeps for p in parts}
        if len(periods) != 1 or len(subs) != 1:
            raise ValueError("the copies of a batch share the control period")
        self.nsub = int(subs.pop())
        self.t_next_min = periods.pop() - 0.25 * sce0.timestep_s
        self.ix = np.array(
            [[s.rail_qpos, s.rail_qvel, s.arm_qpos, s.arm_qvel, s.motor_ctrl, s.muscle_ctrl,
              s.motor_actuator, s.ft_force_adr, s.ft_torque_adr, s.grip_qpos, s.grip_qvel]
             for s in self.scenes],
            dtype=np.int64,
        )  # fmt: skip
        sens = [p.sensor for p in parts]
        self.sen = np.array(
            [[*x.axis_site, x.bias_n, x.alpha, 1.0 if x.alpha == 1.0 else 0.0,
              x.handle_mass_compensation_kg, x.dt_s, sc.motor_implicit_kv_nspm / p.substeps]
             for x, sc, p in zip(sens, self.scenes, parts, strict=True)]
        )  # fmt: skip
        n = len(parts)
        self.dly = np.array([x.delay_ticks for x in sens], dtype=np.int64)
        self.ring = np.zeros((n, max(1, int(self.dly.max()))))
        self.state = np.zeros((n, 18))  # 17: the velocity-switched latch
        self.saf = np.array([_safety_row(p) for p in parts])
        self.active = np.ones(n, dtype=np.bool_)
        self.done = np.zeros(n, dtype=np.int64)
        self.code = np.zeros(n, dtype=np.int64)
        if self.kind == "human":
            self._human_params()
        else:
            self._robot_params()

    def _human_params(self) -> None:
        ctls = [p.role.controller for p in self.parts]
        self.ctl = np.array(
            [[float(c._use_f), float(c._use_v), float(c._need_both), c.rule.force_threshold_n,
              c.rule.velocity_threshold_mps, c.rule.end_velocity_mps, c.rule.end_force_n,
              float(c._end_ticks), c.rule.min_duration_s, c.adm.dt_s, c.adm.mass_kg]
             for c in ctls]
        )  # fmt: skip
        n = len(ctls)
        self.law_kind = np.zeros(n, dtype=np.int64)
        self.law_p = np.zeros((n, 6))
        tables: list[tuple[list[float], list[float], list[float]]] = []
        for i, c in enumerate(ctls):
            law = c.law
            tab: tuple[list[float], list[float], list[float]] = ([0.0, 1.0], [0.0, 0.0], [0.0, 0.0])
            kind, p = _law_code(law)
            self.law_kind[i] = kind
            self.law_p[i, : len(p)] = p
            if kind == 2:
                tab = (list(law.time_s), list(law.damping_nspm), list(law.stiffness_npm))
            tables.append(tab)
        width = max(len(t[0]) for t in tables)
        self.tab_n = np.array([len(t[0]) for t in tables], dtype=np.int64)
        self.tab = tuple(
            np.array([t[k] + [0.0] * (width - len(t[k])) for t in tables], dtype=float)
            for k in range(3)
        )
        self.rest_ck = np.array(
            [[1.0, *c._rest_const] if c._rest_const is not None else [0.0, 0.0, 0.0] for c in ctls]
        )
        self.move_ck = np.array(
            [[1.0, *c._move_const] if c._move_const is not None else [0.0, 0.0, 0.0] for c in ctls]
        )
        arms = [p.role.arm for p in self.parts]
        self.arm = np.array([[a.k, a.c, a.f_max, a.alpha] for a in arms])
        hum, movs = [], []
        for a, sce in zip(arms, self.scenes, strict=True):
            pm = a.partner
            model = 0.0 if pm is None else (
                2.0 if pm.responds_at_once or pm.clock == "planned_start" else 1.0
            )  # fmt: skip
            hum.append([
                float(a.anticipate), a.noise_floor_n, a.noise_cv, model,
                sce.grip_stiffness_npm, sce.grip_damping_nspm,
                float(pm.use_force) if pm else 0.0, float(pm.use_velocity) if pm else 0.0,
                float(pm.need_both) if pm else 0.0, pm.force_threshold_n if pm else 0.0,
                pm.velocity_threshold_mps if pm else 0.0, 0.0,
                float(len(pm.movements)) if pm else 0.0,
            ])  # fmt: skip
            movs.append(list(pm.movements) if pm else [])
        self.hum = np.array(hum)
        width = max(1, max(len(m) for m in movs))
        self.mov = np.zeros((n, width, 3))
        for i, m in enumerate(movs):
            if m:
                self.mov[i, : len(m)] = np.array(m, dtype=float)
        self.adm = np.array([[c.adm.x_m, c.adm.v_mps, c.adm.a_mps2, c.adm.origin_m] for c in ctls])
        for i, (c, a) in enumerate(zip(ctls, arms, strict=True)):
            self.state[i, 3] = float(c.state)
            self.state[i, 6], self.state[i, 7] = c.damping_nspm, c.stiffness_npm
            self.state[i, 8] = a.activation_n
            self.state[i, 11], self.state[i, 12] = a.planned_n, a.force_n
            self.state[i, 13], self.state[i, 14] = float(a.movement), a.clock_start_s
            if c.tank is not None:
                self.state[i, 15] = c.tank.energy_j
            self.state[i, 16] = c._k_end

    def _robot_params(self) -> None:
        roles = [p.role for p in self.parts]
        self.fol = np.array(
            [[r.arm.v_on, float(r.arm.end_ticks), r.arm.origin_alpha, r.arm.felt_alpha,
              r.arm.delay_s, r.arm.f_max, r.arm.rest_c, r.arm.rest_k, r._c, r._k,
              r.arm.noise_floor_n, r.arm.noise_cv]
             for r in roles]
        )  # fmt: skip
        self.sched = np.array(
            [[r.arm.schedule.c0_nspm, r.arm.schedule.c_inf_nspm, r.arm.schedule.k0_npm,
              r.arm.schedule.k_inf_npm, r.arm.schedule.tau_s] for r in roles]
        )  # fmt: skip
        self.fs = np.array(
            [[r.arm._v1, r.arm._v2, float(r.arm.state), r.arm.x_start_m, r.arm.t_mark_s,
              float(r.arm._quiet)] for r in roles]
        )  # fmt: skip
        for i, r in enumerate(roles):
            self.state[i, 12] = r.arm.force_n

    def start(self, f_meas: list[float]) -> None:
        """Each copy's reading of its initial state (the low-pass starts settled on it)."""
        for i, f in enumerate(f_meas):
            self.state[i, 0] = f
            self.state[i, 1] = f
            self.ring[i, :] = f  # the delay line starts full of the initial reading
            self.state[i, 10] = 0.0

    def run_block(
        self, i0: int, i1: int, t_block: np.ndarray, noise_ax: np.ndarray
    ) -> list[tuple[np.ndarray, dict[str, np.ndarray], int, int]]:
        """Step ticks ``i0 <= i < i1`` of every active copy (``noise_ax``: shape ``(N, n)``).

        Returns per copy its loop rows, role columns, ticks done in this block and outcome
        code (0 ok; a copy that stopped earlier gives no rows and its old code).
        """
        n, ncopy = i1 - i0, len(self.parts)
        rows = np.empty((ncopy, n, 17))
        rcols = np.full((ncopy, n, len(ROLE_COLUMNS)), np.nan)  # columns a role leaves NaN
        events = np.empty((ncopy, 3 * n + 3, 3))  # at most three transitions per tick
        self.state[:, 9] = 0.0
        inputs = [
            p.role.inputs(i0, i1) if self.active[c] else None for c, p in enumerate(self.parts)
        ]
        names = _INPUTS[self.kind]
        stacked = [
            np.array([b[k] if b is not None else np.zeros(n) for b in inputs]).reshape(ncopy, n)
            for k in names
        ]
        common = (
            self.step_ptr, self.m_ptr, self.d_ptr, *self.views, self.nsub, self.t_next_min,
            t_block, self.active, self.ix, self.sen, np.ascontiguousarray(noise_ax), self.ring,
            self.dly, *stacked,
        )  # fmt: skip
        was_active = self.active.copy()
        if self.kind == "human":
            self.kernel(
                *common, self.ctl, self.law_kind, self.law_p, self.tab_n, *self.tab,
                self.rest_ck, self.move_ck, self.arm, self.hum, self.mov, self.adm, self.saf,
                self.state, rows, rcols, events,
                self.done, self.code,
            )  # fmt: skip
        else:
            self.kernel(
                *common, self.fol, self.sched, self.fs, self.saf, self.state, rows, rcols, events,
                self.done, self.code,
            )  # fmt: skip
        out = []
        for c, p in enumerate(self.parts):
            if not was_active[c]:
                out.append(
                    (rows[c, :0], {k: np.zeros(0) for k in ROLE_COLUMNS}, 0, int(self.code[c]))
                )
                continue
            arm_log = p.role.arm.events
            ctl_log = p.role.controller.events if self.kind == "human" else arm_log
            for e in events[c, : int(self.state[c, 9])]:
                code = int(e[1])
                log = arm_log if code in _ARM_EVENTS else ctl_log
                log.append((float(e[0]), _EVENTS[code], float(e[2])))
            done = int(self.done[c])
            cols = {name: rcols[c, :done, j] for j, name in enumerate(ROLE_COLUMNS)}
            out.append((rows[c, :done], cols, done, int(self.code[c])))
        return out

    def message(self, code: int, warnings: str, copy: int = 0) -> str:
        """The fault text of an outcome code (the Python loop's words)."""
        stop = protective_stop_message(self.parts[copy].max_handle_force_n)
        return _MESSAGES[code].format(warnings=warnings, protective_stop=stop)


class SingleKernel:
    """A run alone in compiled code: a :class:`BatchKernel` of one copy on the run's scene."""

    def __init__(self, parts: Any) -> None:
        self.batch = BatchKernel([parts])

    def start(self, f_meas: float) -> None:
        """The reading of the initial state."""
        self.batch.start([f_meas])

    def run_block(
        self, i0: int, i1: int, t_block: np.ndarray, noise_ax: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray], int, int]:
        """Step ticks ``i0 <= i < i1``: loop rows, role columns, ticks done and outcome code."""
        return self.batch.run_block(i0, i1, t_block, noise_ax.reshape(1, -1))[0]

    def message(self, code: int, warnings: str) -> str:
        """The fault text of an outcome code (the Python loop's words)."""
        return self.batch.message(code, warnings)


def kernel_for(parts: Any) -> SingleKernel | None:
    """The compiled loop for these parts, or ``None`` (not wanted, not covered, no numba)."""
    if not wanted(parts.nstep) or not supported(parts):
        return None
    try:
        kernel = SingleKernel(parts)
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


__all__ = [
    "AUTO_MIN_TICKS",
    "BatchKernel",
    "SingleKernel",
    "kernel_for",
    "mode",
    "supported",
    "wanted",
]
