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
def law_at(kind, p, tab_t, tab_c, tab_k, t, v, f):  # type: ignore[no-untyped-def]
    """A law's (c, k) at law time ``t`` with the admittance velocity ``v`` and force ``f``.

    kind 0 exponential, 1 linear, 2 table (p = c0, c_inf, k0, k_inf, tau, ramp; the
    damping-only decay is kind 0 with k0 = k_inf = 0); 3 velocity-switched (p = low, high,
    switch speed); 4 intention damping (p = nominal, gain, min, max); 5 constant (p = c, k)
    (coopcarry.impedance, coopcarry.comparison_laws).
    """
    if kind == 0:
        e = math.exp(-t / p[4]) if t > 0.0 else 1.0
        return p[1] + (p[0] - p[1]) * e, p[3] + (p[2] - p[3]) * e
    if kind == 1:
        s = min(max(t / p[5], 0.0), 1.0)
        return p[0] + (p[1] - p[0]) * s, p[2] + (p[3] - p[2]) * s
    if kind == 5:  # constant (the human's model of a constant law)
        return p[0], p[1]
    if kind == 3:
        slowing = (f - p[0] * v) * v < 0.0
        return (p[1] if slowing and abs(v) < p[2] else p[0]), 0.0
    if kind == 4:
        cn, g = p[0], p[1]
        e = f - cn * v
        s = e * v
        c = cn - g * abs(e) if s > 0.0 else (cn + g * abs(e) if s < 0.0 else cn)
        return (p[2] if c < p[2] else (p[3] if c > p[3] else c)), 0.0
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
def rebase(adm, events, nev, t, kind):  # type: ignore[no-untyped-def]
    """Measure x from the current position (Admittance.rebase) and log the transition."""
    position = adm[3] + adm[0]
    adm[3] = position
    adm[0] = position - adm[3]
    events[nev, 0], events[nev, 1], events[nev, 2] = t, kind, adm[3] + adm[0]
    return nev + 1


@nb.njit(cache=True, nogil=True)
def tank_pay(s, k_before, k0, k1, k2, x_m, x_end_m, capacity):  # type: ignore[no-untyped-def]
    """The tank's stage stiffnesses (coopcarry.safety.EnergyTank.pay); s[15] is its energy."""
    if abs(x_m) > abs(x_end_m):
        big, small = x_m, x_end_m
    else:
        big, small = x_end_m, x_m
    x = big if k2 > k_before else small
    half_x2 = 0.5 * x * x
    cost = (k2 - k_before) * half_x2
    if cost <= s[15]:
        e = s[15] - cost
        s[15] = e if e < capacity else capacity
        return k0, k1, k2
    cap = k_before + s[15] / half_x2
    s[15] = 0.0
    return min(k0, cap), min(k1, cap), min(k2, cap)


@nb.njit(cache=True, nogil=True)
def envelope(adm, saf):  # type: ignore[no-untyped-def]
    """Velocity limit and soft walls (coopcarry.controller.FollowerController._envelope)."""
    v, v_max, two_a = adm[1], saf[2], saf[6]
    if v > v_max or v < -v_max:
        v = v_max if v > 0.0 else -v_max
        adm[1] = v
        adm[2] = 0.0
    p = adm[3] + adm[0]
    if v > 0.0:
        d = saf[1] - p
        if v * v > two_a * d:
            adm[1] = np.sqrt(two_a * d) if d > 0.0 else 0.0
            adm[2] = 0.0
    elif v < 0.0:
        d = p - saf[0]
        if v * v > two_a * d:
            adm[1] = -np.sqrt(two_a * d) if d > 0.0 else 0.0
            adm[2] = 0.0
    # Past a wall the braking above has already stopped any velocity further out.
    if p > saf[1]:
        adm[0] = saf[1] - adm[3]
    elif p < saf[0]:
        adm[0] = saf[0] - adm[3]


# Per-copy scratch of one tick, between the controllers and the step (columns of ``tmp``).
_XO, _VO, _XH, _VH, _FH, _XC, _VC, _FM, _AC, _C, _K, _ST = range(12)
# Extra scratch of the robot-leads kernel: the follower's truth columns.
_TC, _TK, _TX, _TT = 12, 13, 14, 15


@nb.njit(cache=True, nogil=True)
def _guard(x_cmd, v_cmd, f_m, x_obj, x_hand):  # type: ignore[no-untyped-def]
    """0, or the outcome code of a set-point the loop must not send (as the Python loop)."""
    if not (x_cmd * x_cmd + v_cmd * v_cmd + f_m * f_m < 1e18):
        return 1
    if not (x_obj * x_obj < 100.0 and x_hand * x_hand < 100.0):
        return 2
    return 0


@nb.njit(cache=True, nogil=True)
def _actuate(ctrl, ix, x_cmd, v_cmd, f_m):  # type: ignore[no-untyped-def]
    """One copy's set-points: motor ``[x_des, v_des]`` and the muscle force."""
    mc, mu = ix[4], ix[5]
    ctrl[mc] = x_cmd
    ctrl[mc + 1] = v_cmd
    ctrl[mu] = f_m


@nb.njit(cache=True, nogil=True)
def _step_all(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, time1, nsub, t, t_next_min, active, CODE, DONE, j
):  # fmt: skip
    """``mj_step`` of the whole model.  ``False`` when MuJoCo reset the state: every copy still
    running then ends on this tick with the reset code."""
    for _ in range(nsub):
        mj_step(step_ptr, m_ptr, d_ptr)
    if time1[0] >= t_next_min + t:
        return True
    for c in range(active.size):
        if active[c]:
            CODE[c], DONE[c], active[c] = 3, j, False
    return False


@nb.njit(cache=True, nogil=True)
def _record(qvel, qacc, sd, actf, ix, sen, tmp, noise, row):  # type: ignore[no-untyped-def]
    """The tick's row of one copy after the step; returns its reading (next ``f_meas``).  The
    acceleration and motor force are those the integrator applied over the period (the Python
    loop's ``dv / dt`` and ``actuator_force - kv dv``); ``qacc`` goes last."""
    rv, ma, fa, ta = ix[1], ix[6], ix[7], ix[8]
    fx, fy, fz = sd[fa], sd[fa + 1], sd[fa + 2]
    dv = qvel[rv] - tmp[_VO]
    row[0], row[1], row[2], row[3] = tmp[_XO], tmp[_VO], dv / sen[7], actf[ma] - sen[8] * dv
    row[4], row[5], row[6], row[7] = tmp[_XC], tmp[_VC], tmp[_FH], tmp[_XH]
    row[8], row[9], row[10], row[11], row[12] = tmp[_VH], tmp[_FM], fx, fy, fz
    row[13], row[14], row[15], row[16] = sd[ta], sd[ta + 1], sd[ta + 2], qacc[rv]
    return sen[0] * fx + sen[1] * fy + sen[2] * fz + sen[3] + noise


@nb.njit(cache=True, nogil=True)
def _delayed(r, ring, delay, s):  # type: ignore[no-untyped-def]
    """The reading the next tick acts on: ``r`` itself, or the one ``delay`` ticks older from
    the delay line ``ring`` (position in ``s[10]``), ``r`` taking its place (the Python loop's
    delay line)."""
    if delay == 0:
        return r
    pos = int(s[10])
    out = ring[pos]
    ring[pos] = r
    s[10] = pos + 1 if pos + 1 < delay else 0
    return out


@nb.njit(cache=True, nogil=True)
def noise_sd(floor, cv, f):  # type: ignore[no-untyped-def]
    """Motor noise std at muscle force ``f`` (coopcarry.human.motor_noise_sd)."""
    s = cv * f
    return math.sqrt(floor * floor + s * s)


@nb.njit(cache=True, nogil=True)
def partner_force(  # type: ignore[no-untyped-def]
    hum, mov, s, lk, lp, tt, tcv, tkv, t, x_hand, v_obj, f_hand, x_eq, v_eq, events, nev
):  # fmt: skip
    """The leader's internal model of its partner's law (coopcarry.human.LeaderArm
    ._partner_force); returns ``(force, nev)``.  s[13] movement index, s[14] clock start."""
    nmov = int(hum[12])
    mi = int(s[13])
    while mi < nmov and t >= mov[mi, 1]:
        mi += 1
        s[14] = np.nan
    s[13] = mi
    if mi >= nmov:
        return 0.0, nev
    start_s, start_m = mov[mi, 0], mov[mi, 2]
    if t < start_s:
        return 0.0, nev
    if s[14] != s[14]:
        if hum[3] == 2.0:
            s[14] = start_s
        else:
            f_hit = abs(f_hand) > hum[9]
            v_hit = abs(v_obj) > hum[10]
            if hum[8] != 0.0:
                hit = f_hit and v_hit
            else:
                hit = (hum[6] != 0.0 and f_hit) or (hum[7] != 0.0 and v_hit)
            if not hit:
                return 0.0, nev
            s[14] = t
        events[nev, 0], events[nev, 1], events[nev, 2] = t, 5.0, x_hand
        nev += 1
    dx = x_eq - start_m
    cc, kk = law_at(lk, lp, tt, tcv, tkv, t - s[14], v_eq, f_hand)
    return cc * v_eq + kk * dx, nev


@nb.njit(cache=True, nogil=True)
def human_leads_batch(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, qpos, qvel, qacc, ctrl, sd, actf, time1, nsub, t_next_min, t_list,
    active, IX, SEN, NOISE_AX, RING, DLY, X_EQ, V_EQ, F_FF, NOISE_M, CTL, LAW_KIND, LAW_P,
    TAB_N, TAB_T, TAB_C, TAB_K, REST_CK, MOVE_CK, ARM, HUM, MOV, ADM, SAF, S, ROWS, RCOLS, EVENTS,
    DONE, CODE,
):  # fmt: skip
    """Ticks of ``N`` human-leads carries in one model (``N = 1``: a run alone).

    Per copy ``c`` (row ``c`` of every capitalised array): ix ``rq rv aq av mc mu ma fa ta gq
    gv``; sen ``u0 u1 u2 bias alpha no_lp m_comp dt kv_step``; ctl ``use_f use_v need_both f_thr
    v_thr end_v end_f end_ticks min_dur h mass``; rest_ck / move_ck ``(flag, c, k)``; arm ``k c
    f_max alpha``; hum ``anticipate noise_floor noise_cv model(0 none, 1 felt, 2 at planned start)
    k_grip c_grip use_f use_v need_both f_thr v_thr . n_movements``; mov ``(start_s, end_s,
    start_m)`` per planned movement; adm ``x v a origin``; s ``f_meas f_lp a_cmd state onset
    quiet damping stiffness activation nev ring_pos planned force movement clock_start
    tank_energy k_end``; saf ``soft_lo soft_hi v_max f_handle_max tank capacity 2*braking c_lo
    c_hi k_lo k_hi``; ring the sensor's delay line of ``dly`` readings.  Each copy runs
    exactly the arithmetic of the Python loop and roles; the copies meet only in ``mj_step``,
    where independent carries do not interact.
    """
    N = IX.shape[0]
    n = t_list.size
    tmp = np.empty((N, 12))
    for c in range(N):
        DONE[c] = 0
    for j in range(n):
        t = t_list[j]
        live = 0
        for c in range(N):
            if not active[c]:
                continue
            ix, sen, ctl, s, adm, arm, tc = IX[c], SEN[c], CTL[c], S[c], ADM[c], ARM[c], tmp[c]
            rq, rv, aq, av = ix[0], ix[1], ix[2], ix[3]
            x_obj, x_hand, v_obj, v_hand = qpos[rq], qpos[aq], qvel[rv], qvel[av]
            f_lp, f_h = sensed_force(s[0], s[1], s[2], sen)
            s[1] = f_lp
            saf = SAF[c]
            if abs(f_h) > saf[3]:  # protective stop (coopcarry.simulation)
                CODE[c], DONE[c], active[c] = 4, j, False
                continue
            # ---- controller (coopcarry.controller.FollowerController.step) ----------------
            state, onset, quiet = s[3], s[4], s[5]
            nev = int(s[9])
            if state == 0.0:
                f_hit = abs(f_h) > ctl[3]
                v_hit = abs(adm[1]) > ctl[4]
                if ctl[2] != 0.0:
                    hit = f_hit and v_hit
                else:
                    hit = (ctl[0] != 0.0 and f_hit) or (ctl[1] != 0.0 and v_hit)
                if hit:
                    state = 1.0
                    onset = t
                    quiet = 0.0
                    s[17] = 0.0  # the velocity-switched law's latch
                    nev = rebase(adm, EVENTS[c], nev, t, 0.0)
            else:
                q = abs(adm[1]) < ctl[5] and abs(f_h) < ctl[6]
                quiet = quiet + 1.0 if q else 0.0
                if quiet >= ctl[7] and t - onset >= ctl[8]:
                    state = 0.0
                    nev = rebase(adm, EVENTS[c], nev, t, 1.0)
            h, mass = ctl[9], ctl[10]
            const = MOVE_CK[c] if state == 1.0 else REST_CK[c]
            if const[0] != 0.0:
                cc, kk = const[1], const[2]
                c1, k1, c2, k2 = cc, kk, cc, kk
            else:
                tl = t - onset
                lk, lp, nt = LAW_KIND[c], LAW_P[c], TAB_N[c]
                tt, tcv, tkv = TAB_T[c, :nt], TAB_C[c, :nt], TAB_K[c, :nt]
                av_, f_ = adm[1], f_h  # the period's start state, held over it (Admittance.step)
                cc, kk = law_at(lk, lp, tt, tcv, tkv, tl, av_, f_)
                c1, k1 = law_at(lk, lp, tt, tcv, tkv, tl + 0.5 * h, av_, f_)
                c2, k2 = law_at(lk, lp, tt, tcv, tkv, tl + h, av_, f_)
                # a law that switches once per movement holds its high damping to the next
                # onset (FollowerController.step, latched_damping_nspm)
                if lk == 3 and state == 1.0 and (s[17] != 0.0 or cc == lp[1]):
                    s[17] = 1.0
                    cc, c1, c2 = lp[1], lp[1], lp[1]
            # the envelope's impedance bounds (coopcarry.controller.FollowerController.step)
            cl, chh, kl, kh_ = saf[7], saf[8], saf[9], saf[10]
            cc, c1, c2 = min(max(cc, cl), chh), min(max(c1, cl), chh), min(max(c2, cl), chh)
            kk, k1, k2 = min(max(kk, kl), kh_), min(max(k1, kl), kh_), min(max(k2, kl), kh_)
            if saf[4] != 0.0:  # the energy tank (coopcarry.safety)
                kk, k1, k2 = tank_pay(s, s[16], kk, k1, k2, adm[0], adm[0] + h * adm[1], saf[5])
                e = s[15] + cc * adm[1] * adm[1] * h
                s[15] = e if e < saf[5] else saf[5]
            s[16] = k2
            integrate(adm, f_h, cc, kk, c1, k1, c2, k2, h, mass)
            envelope(adm, saf)
            x_cmd, v_cmd, a_cmd = adm[3] + adm[0], adm[1], adm[2]
            # ---- leader arm (coopcarry.human.LeaderArm.step) --------------------------
            kh, ch_ = arm[0], arm[1]
            hum = HUM[c]
            x_eq, v_eq = X_EQ[c, j], V_EQ[c, j]
            u = kh * x_eq + ch_ * v_eq + F_FF[c, j]
            if hum[3] != 0.0:
                f_hand = -(hum[4] * qpos[ix[9]] + hum[5] * qvel[ix[10]])
                lk, lp, nt = LAW_KIND[c], LAW_P[c], TAB_N[c]
                f_pm, nev = partner_force(
                    hum, MOV[c], s, lk, lp, TAB_T[c, :nt], TAB_C[c, :nt], TAB_K[c, :nt], t,
                    x_hand, v_obj, f_hand, x_eq, v_eq, EVENTS[c], nev,
                )  # fmt: skip
                u += f_pm
            nc = s[11] + (u - s[11]) / arm[3] if hum[0] != 0.0 else u
            s[11] = u
            nc += NOISE_M[c, j] * noise_sd(hum[1], hum[2], s[12])
            act = s[8] + arm[3] * (nc - s[8])  # only the neural command is filtered
            fa_ = act - kh * x_hand - ch_ * v_hand
            fmax = arm[2]
            arm_f = fmax if fa_ > fmax else (-fmax if fa_ < -fmax else fa_)
            s[12] = arm_f
            s[2], s[3], s[4], s[5], s[8], s[9] = a_cmd, state, onset, quiet, act, nev
            code = _guard(x_cmd, v_cmd, arm_f, x_obj, x_hand)
            if code != 0:
                CODE[c], DONE[c], active[c] = code, j, False
                continue
            _actuate(ctrl, ix, x_cmd, v_cmd, arm_f)
            tc[_XO], tc[_VO], tc[_XH], tc[_VH], tc[_FH] = x_obj, v_obj, x_hand, v_hand, f_h
            tc[_XC], tc[_VC], tc[_FM], tc[_AC], tc[_C], tc[_K], tc[_ST] = (
                x_cmd, v_cmd, arm_f, a_cmd, cc, kk, state
            )  # fmt: skip
            live += 1
        if live == 0:
            return
        if not _step_all(step_ptr, m_ptr, d_ptr, time1, nsub, t, t_next_min, active, CODE, DONE, j):
            return
        for c in range(N):
            if not active[c]:
                continue
            tc = tmp[c]
            r = _record(qvel, qacc, sd, actf, IX[c], SEN[c], tc, NOISE_AX[c, j], ROWS[c, j])
            S[c, 0] = _delayed(r, RING[c], DLY[c], S[c])
            rc = RCOLS[c, j]
            rc[0], rc[1], rc[2], rc[3] = tc[_AC], tc[_C], tc[_K], tc[_ST]
            if SAF[c, 4] != 0.0:
                rc[8] = S[c, 15]
            DONE[c] = j + 1


@nb.njit(cache=True, nogil=True)
def robot_leads_batch(  # type: ignore[no-untyped-def]
    step_ptr, m_ptr, d_ptr, qpos, qvel, qacc, ctrl, sd, actf, time1, nsub, t_next_min, t_list,
    active, IX, SEN, NOISE_AX, RING, DLY, X_SET, V_SET, A_SET, NOISE_M, FOL, SCHED, FS, SAF, S,
    ROWS, RCOLS, EVENTS, DONE, CODE,
):  # fmt: skip
    """Ticks of ``N`` robot-leads carries in one model (``N = 1``: a run alone).

    Per copy: fol ``v_on end_ticks origin_alpha felt_alpha delay f_max rest_c rest_k servo_c
    servo_k noise_floor noise_cv``; sched ``c0 c_inf k0 k_inf tau``; fs ``v1 v2 state x_start
    t_mark quiet``; saf as :func:`human_leads_batch` (only its handle force limit); s
    ``f_meas f_lp a_cmd . . . . . . nev ring_pos . force``; the rest as
    :func:`human_leads_batch`.
    """
    N = IX.shape[0]
    n = t_list.size
    tmp = np.empty((N, 16))
    for c in range(N):
        DONE[c] = 0
    for j in range(n):
        t = t_list[j]
        live = 0
        for c in range(N):
            if not active[c]:
                continue
            ix, sen, fol, sched, fs, s, tc = IX[c], SEN[c], FOL[c], SCHED[c], FS[c], S[c], tmp[c]
            events = EVENTS[c]
            rq, rv, aq, av = ix[0], ix[1], ix[2], ix[3]
            x_obj, x_hand, v_obj, v_hand = qpos[rq], qpos[aq], qvel[rv], qvel[av]
            f_lp, f_h = sensed_force(s[0], s[1], s[2], sen)
            s[1] = f_lp
            if abs(f_h) > SAF[c, 3]:  # protective stop (coopcarry.simulation)
                CODE[c], DONE[c], active[c] = 4, j, False
                continue
            nev = int(s[9])
            v_on, felt_alpha = fol[0], fol[3]
            # ---- follower arm (coopcarry.human.FollowerArm.step) -----------------------
            fs[0] += felt_alpha * (v_hand - fs[0])
            fs[1] += felt_alpha * (fs[0] - fs[1])
            speed = abs(fs[1])
            if fs[2] == 0.0:
                if speed > v_on:
                    fs[2] = 1.0
                    fs[4] = t
                    events[nev, 0], events[nev, 1], events[nev, 2] = t, 2.0, x_hand
                    nev += 1
                else:
                    fs[3] += fol[2] * (x_hand - fs[3])
            if fs[2] == 1.0 and t - fs[4] >= fol[4] - 1e-12:
                fs[2] = 2.0
                fs[4] = t
                events[nev, 0], events[nev, 1], events[nev, 2] = t, 3.0, x_hand
                nev += 1
            if fs[2] == 2.0:
                fs[5] = fs[5] + 1.0 if speed < 0.5 * v_on else 0.0
                if fs[5] >= fol[1]:
                    fs[2] = 0.0
                    fs[5] = 0.0
                    events[nev, 0], events[nev, 1], events[nev, 2] = t, 4.0, x_hand
                    nev += 1
            if fs[2] == 2.0:
                clock = t - fs[4]
                e = math.exp(-clock / sched[4]) if clock > 0.0 else 1.0
                cc = sched[1] + (sched[0] - sched[1]) * e
                kk = sched[3] + (sched[2] - sched[3]) * e
            else:
                clock = 0.0
                cc, kk = fol[6], fol[7]
            nsd = noise_sd(fol[10], fol[11], s[12])
            ff = -(cc * v_hand + kk * (x_hand - fs[3])) + NOISE_M[c, j] * nsd
            fmax = fol[5]
            f_m = fmax if ff > fmax else (-fmax if ff < -fmax else ff)
            s[12] = f_m
            x_cmd, v_cmd, a_cmd = X_SET[c, j], V_SET[c, j], A_SET[c, j]
            s[2], s[9] = a_cmd, nev
            code = _guard(x_cmd, v_cmd, f_m, x_obj, x_hand)
            if code != 0:
                CODE[c], DONE[c], active[c] = code, j, False
                continue
            _actuate(ctrl, ix, x_cmd, v_cmd, f_m)
            tc[_XO], tc[_VO], tc[_XH], tc[_VH], tc[_FH] = x_obj, v_obj, x_hand, v_hand, f_h
            tc[_XC], tc[_VC], tc[_FM], tc[_AC] = x_cmd, v_cmd, f_m, a_cmd
            tc[_TC], tc[_TK], tc[_TX], tc[_TT] = cc, kk, fs[3], clock
            live += 1
        if live == 0:
            return
        if not _step_all(step_ptr, m_ptr, d_ptr, time1, nsub, t, t_next_min, active, CODE, DONE, j):
            return
        for c in range(N):
            if not active[c]:
                continue
            tc = tmp[c]
            r = _record(qvel, qacc, sd, actf, IX[c], SEN[c], tc, NOISE_AX[c, j], ROWS[c, j])
            S[c, 0] = _delayed(r, RING[c], DLY[c], S[c])
            rc = RCOLS[c, j]
            fol = FOL[c]
            rc[0], rc[1], rc[2], rc[3] = tc[_AC], fol[8], fol[9], 2.0
            rc[4], rc[5], rc[6], rc[7] = tc[_TC], tc[_TK], tc[_TX], tc[_TT]
            DONE[c] = j + 1
