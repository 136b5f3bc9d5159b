"""The numba functions behind :mod:`coopcarry.kernel` (imported only when a run uses them).

Module-level functions, so numba's on-disk cache (``__pycache__`` beside this file) holds them
across processes; nothing process-specific (addresses) is compiled in: the address of
``mj_step`` and the model and data pointers come in as integer arguments.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def mj_step(typingctx, fn, m, d):  # type: ignore[no-untyped-def]
    """Call ``void mj_step(const mjModel*, mjData*)`` at address ``fn`` (all three are ints:
    nothing process-specific is compiled in, so the on-disk cache stays valid)."""
    sig = types.void(types.uintp, types.uintp, types.uintp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        vp = ir.IntType(8).as_pointer()
        fn_type = ir.FunctionType(ir.VoidType(), [vp, vp])
        fptr = builder.inttoptr(args[0], fn_type.as_pointer())
        builder.call(fptr, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return sig, codegen


@nb.njit(cache=True, nogil=True)
def law_at(kind, p, tab_t, tab_c, tab_k, t):  # type: ignore[no-untyped-def]
    # kind 0 exponential, 1 linear, 2 table; p = (c0, c_inf, k0, k_inf, tau, ramp)
    if kind == 0:
        e = math.exp(-t / p[4]) if t > 0.0 else 1.0
        return p[1] + (p[0] - p[1]) * e, p[3] + (p[2] - p[3]) * e
    if kind == 1:
        s = min(max(t / p[5], 0.0), 1.0)
        return p[0] + (p[1] - p[0]) * s, p[2] + (p[3] - p[2]) * s
    n = tab_t.size
    if t <= tab_t[0]:
        return tab_c[0], tab_k[0]
    if t >= tab_t[n - 1]:
        return tab_c[n - 1], tab_k[n - 1]
    i = np.searchsorted(tab_t, t, side="right") - 1
    w = (t - tab_t[i]) / (tab_t[i + 1] - tab_t[i])
    return tab_c[i] + w * (tab_c[i + 1] - tab_c[i]), tab_k[i] + w * (tab_k[i + 1] - tab_k[i])


@nb.njit(cache=True, nogil=True)
def integrate(st, f, c0, k0, c1, k1, c2, k2, h, m):  # type: ignore[no-untyped-def]
    # st[0] x, st[1] v, st[2] a  (coopcarry.admittance.Admittance.integrate)
    x, v = st[0], st[1]
    if m > 0.0:
        a1 = (f - c0 * v - k0 * x) / m
        xb, vb = x + 0.5 * h * v, v + 0.5 * h * a1
        a2 = (f - c1 * vb - k1 * xb) / m
        xc, vc = x + 0.5 * h * vb, v + 0.5 * h * a2
        a3 = (f - c1 * vc - k1 * xc) / m
        xd, vd = x + h * vc, v + h * a3
        a4 = (f - c2 * vd - k2 * xd) / m
        st[0] = x + h / 6.0 * (v + 2.0 * vb + 2.0 * vc + vd)
        st[1] = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        st[2] = (f - c2 * st[1] - k2 * st[0]) / m
        return
    d1 = (f - k0 * x) / c0
    d2 = (f - k1 * (x + 0.5 * h * d1)) / c1
    d3 = (f - k1 * (x + 0.5 * h * d2)) / c1
    d4 = (f - k2 * (x + h * d3)) / c2
    st[0] = x + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    v_new = (f - k2 * st[0]) / c2
    st[2] = (v_new - v) / h
    st[1] = v_new


@nb.njit(cache=True, nogil=True)
def sensed_force(f_meas, f_lp, a_cmd, sen):  # type: ignore[no-untyped-def]
    """The controller's force from the previous tick's reading (coopcarry.simulation)."""
    if sen[5] != 0.0:  # low-pass off: the reading itself
        f_lp = f_meas
    else:
        f_lp = f_lp + sen[4] * (f_meas - f_lp)
    return f_lp, -f_lp + sen[6] * a_cmd


@nb.njit(cache=True, nogil=True)
def actuate_step_record(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, qacc, ctrl, sd, actf, time1, ix, sen, t, x_obj, v_obj, x_hand,
    v_hand, f_h, x_cmd, v_cmd, f_m, noise_ax, row,
):  # fmt: skip
    """Guards, set-points, ``mj_step``, reset check and the tick's row, as the Python loop.

    Returns the outcome code (0 ok, 1 bad set-point, 2 diverged, 3 reset) and the tick's
    reading (the next tick's ``f_meas``).
    """
    rv, mc, mu, ma, fa, ta, nsub = ix[1], ix[4], ix[5], ix[6], ix[7], ix[8], ix[9]
    if not (x_cmd * x_cmd + v_cmd * v_cmd + f_m * f_m < 1e18):
        return 1, 0.0
    if not (x_obj * x_obj < 100.0 and x_hand * x_hand < 100.0):
        return 2, 0.0
    ctrl[mc] = x_cmd
    ctrl[mc + 1] = v_cmd
    ctrl[mu] = f_m
    for _ in range(nsub):
        mj_step(step_ptr, m_ptr, d_ptr)
    if time1[0] < sen[7] + t:
        return 3, 0.0
    fx, fy, fz = sd[fa], sd[fa + 1], sd[fa + 2]
    f_meas = sen[0] * fx + sen[1] * fy + sen[2] * fz + sen[3] + noise_ax
    row[0], row[1], row[2], row[3] = x_obj, v_obj, qacc[rv], actf[ma]
    row[4], row[5], row[6], row[7] = x_cmd, v_cmd, f_h, x_hand
    row[8], row[9], row[10], row[11], row[12] = v_hand, f_m, fx, fy, fz
    row[13], row[14], row[15] = sd[ta], sd[ta + 1], sd[ta + 2]
    return 0, f_meas


@nb.njit(cache=True, nogil=True)
def rebase(adm, events, nev, t, kind):  # type: ignore[no-untyped-def]
    """Measure x from the current position (Admittance.rebase) and log the transition."""
    position = adm[3] + adm[0]
    adm[3] = position
    adm[0] = position - adm[3]
    events[nev, 0], events[nev, 1], events[nev, 2] = t, kind, adm[3] + adm[0]
    return nev + 1


@nb.njit(cache=True, nogil=True)
def human_leads_block(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, qpos, qvel, qacc, ctrl, sd, actf, time1, ix, sen, t_list, noise_ax,
    x_eq, v_eq, f_ff, noise_m, ctl, law_kind, law_p, tab_t, tab_c, tab_k, rest_ck,
    move_ck, arm, adm, s, rows, rcols, events,
):  # fmt: skip
    # ix: rq rv aq av mc mu ma fa ta nsub; sen: u0 u1 u2 bias alpha no_lp m_comp t_next_min
    # ctl: use_f use_v need_both f_thr v_thr end_v end_f end_ticks min_dur h mass
    # rest_ck / move_ck: (flag, c, k); arm: k c f_max alpha
    # adm: x v a origin; s: f_meas f_lp a_cmd state onset quiet damping stiffness arm_f nev
    rq, rv, aq, av = ix[0], ix[1], ix[2], ix[3]
    use_f, use_v, need_both = ctl[0] != 0.0, ctl[1] != 0.0, ctl[2] != 0.0
    f_thr, v_thr, end_v, end_f = ctl[3], ctl[4], ctl[5], ctl[6]
    end_ticks, min_dur, h, mass = ctl[7], ctl[8], ctl[9], ctl[10]
    kh, chh, fmax, alpha_a = arm[0], arm[1], arm[2], arm[3]
    f_meas, f_lp, a_cmd = s[0], s[1], s[2]
    state, onset, quiet = s[3], s[4], s[5]
    arm_f = s[8]
    nev = int(s[9])
    n = t_list.size
    code, done = 0, n
    for j in range(n):
        t = t_list[j]
        x_obj, x_hand, v_obj, v_hand = qpos[rq], qpos[aq], qvel[rv], qvel[av]
        f_lp, f_h = sensed_force(f_meas, f_lp, a_cmd, sen)
        # ---- controller (coopcarry.controller.FollowerController.step) --------------------
        if state == 0.0:
            f_hit = abs(f_h) > f_thr
            v_hit = abs(adm[1]) > v_thr
            hit = (f_hit and v_hit) if need_both else ((use_f and f_hit) or (use_v and v_hit))
            if hit:
                state = 1.0
                onset = t
                quiet = 0.0
                nev = rebase(adm, events, nev, t, 0.0)
        else:
            q = abs(adm[1]) < end_v and abs(f_h) < end_f
            quiet = quiet + 1.0 if q else 0.0
            if quiet >= end_ticks and t - onset >= min_dur:
                state = 0.0
                nev = rebase(adm, events, nev, t, 1.0)
        const = move_ck if state == 1.0 else rest_ck
        if const[0] != 0.0:
            c, k = const[1], const[2]
            integrate(adm, f_h, c, k, c, k, c, k, h, mass)
        else:
            tl = t - onset
            c, k = law_at(law_kind, law_p, tab_t, tab_c, tab_k, tl)
            c1, k1 = law_at(law_kind, law_p, tab_t, tab_c, tab_k, tl + 0.5 * h)
            c2, k2 = law_at(law_kind, law_p, tab_t, tab_c, tab_k, tl + h)
            integrate(adm, f_h, c, k, c1, k1, c2, k2, h, mass)
        x_cmd, v_cmd, a_cmd = adm[3] + adm[0], adm[1], adm[2]
        # ---- leader arm (coopcarry.human.LeaderArm.step) ------------------------------
        u = kh * (x_eq[j] - x_hand) + chh * (v_eq[j] - v_hand) + f_ff[j]
        fa_ = arm_f + alpha_a * (u + noise_m[j] - arm_f)
        arm_f = fmax if fa_ > fmax else (-fmax if fa_ < -fmax else fa_)
        # ---- guards, actuate, step, record ----------------------------------------------
        code, reading = actuate_step_record(
            step_ptr, m_ptr, d_ptr, qacc, ctrl, sd, actf, time1, ix, sen, t, x_obj, v_obj,
            x_hand, v_hand, f_h, x_cmd, v_cmd, arm_f, noise_ax[j], rows[j],
        )  # fmt: skip
        if code != 0:
            done = j
            break
        f_meas = reading
        rc = rcols[j]
        rc[0], rc[1], rc[2], rc[3] = a_cmd, c, k, state
    s[0], s[1], s[2], s[3], s[4], s[5], s[8], s[9] = (
        f_meas, f_lp, a_cmd, state, onset, quiet, arm_f, nev
    )  # fmt: skip
    return done, code


@nb.njit(cache=True, nogil=True)
def robot_leads_block(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, qpos, qvel, qacc, ctrl, sd, actf, time1, ix, sen, t_list,
    noise_ax, x_set, v_set, a_set, noise_m, fol, sched, fs, s, rows, rcols, events,
):  # fmt: skip
    # fol: v_on end_ticks origin_alpha felt_alpha delay f_max rest_c rest_k servo_c servo_k
    # sched: c0 c_inf k0 k_inf tau; fs: v1 v2 state x_start t_mark quiet
    # s: f_meas f_lp a_cmd . . . . . . nev
    rq, rv, aq, av = ix[0], ix[1], ix[2], ix[3]
    v_on, end_ticks, origin_alpha, felt_alpha = fol[0], fol[1], fol[2], fol[3]
    delay, fmax, rest_c, rest_k, servo_c, servo_k = fol[4], fol[5], fol[6], fol[7], fol[8], fol[9]
    f_meas, f_lp, a_cmd = s[0], s[1], s[2]
    v1, v2, state, x_start, t_mark, quiet = fs[0], fs[1], fs[2], fs[3], fs[4], fs[5]
    nev = int(s[9])
    n = t_list.size
    code, done = 0, n
    for j in range(n):
        t = t_list[j]
        x_obj, x_hand, v_obj, v_hand = qpos[rq], qpos[aq], qvel[rv], qvel[av]
        f_lp, f_h = sensed_force(f_meas, f_lp, a_cmd, sen)
        # ---- follower arm (coopcarry.human.FollowerArm.step) ---------------------------
        v1 += felt_alpha * (v_hand - v1)
        v2 += felt_alpha * (v1 - v2)
        speed = abs(v2)
        if state == 0.0:
            if speed > v_on:
                state = 1.0
                t_mark = t
                events[nev, 0], events[nev, 1], events[nev, 2] = t, 2.0, x_hand
                nev += 1
            else:
                x_start += origin_alpha * (x_hand - x_start)
        if state == 1.0 and t - t_mark >= delay - 1e-12:
            state = 2.0
            t_mark = t
            events[nev, 0], events[nev, 1], events[nev, 2] = t, 3.0, x_hand
            nev += 1
        if state == 2.0:
            quiet = quiet + 1.0 if speed < 0.5 * v_on else 0.0
            if quiet >= end_ticks:
                state = 0.0
                quiet = 0.0
                events[nev, 0], events[nev, 1], events[nev, 2] = t, 4.0, x_hand
                nev += 1
        if state == 2.0:
            clock = t - t_mark
            e = math.exp(-clock / sched[4]) if clock > 0.0 else 1.0
            c = sched[1] + (sched[0] - sched[1]) * e
            k = sched[3] + (sched[2] - sched[3]) * e
        else:
            clock = 0.0
            c, k = rest_c, rest_k
        ff = -(c * v_hand + k * (x_hand - x_start)) + noise_m[j]
        f_m = fmax if ff > fmax else (-fmax if ff < -fmax else ff)
        x_cmd, v_cmd, a_cmd = x_set[j], v_set[j], a_set[j]
        # ---- guards, actuate, step, record ----------------------------------------------
        code, reading = actuate_step_record(
            step_ptr, m_ptr, d_ptr, qacc, ctrl, sd, actf, time1, ix, sen, t, x_obj, v_obj,
            x_hand, v_hand, f_h, x_cmd, v_cmd, f_m, noise_ax[j], rows[j],
        )  # fmt: skip
        if code != 0:
            done = j
            break
        f_meas = reading
        rc = rcols[j]
        rc[0], rc[1], rc[2], rc[3] = a_cmd, servo_c, servo_k, 2.0
        rc[4], rc[5], rc[6], rc[7] = c, k, x_start, clock
    s[0], s[1], s[2], s[9] = f_meas, f_lp, a_cmd, nev
    fs[0], fs[1], fs[2], fs[3], fs[4], fs[5] = v1, v2, state, x_start, t_mark, quiet
    return done, code
