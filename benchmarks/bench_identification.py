"""Speed of the recursive estimators, and ff-RLS side by side with padasip's FilterRLS.

Not a test. Run from the repository root::

    PYTHONPATH=src python benchmarks/bench_identification.py

padasip is optional (``pip install padasip``); without it the comparison is skipped.
padasip's ``FilterRLS(n, mu, eps)`` is RLS with forgetting factor ``mu`` and initial
``R = I / eps``; we map ``mu = lam``, ``eps = 1 / p0`` and zero initial weights, so both
implement K = P phi / (lam + phi^T P phi), P <- (P - K phi^T P) / lam from the same start.
padasip's ``run`` records the weights *before* each update; we compare after-update values.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from coopcarry.identification import ESTIMATORS, physical_regressor

TUNING = {"ff": 0.98, "kf": 1e-2, "ng": 0.5, "ug": 1e-2}


def synthetic_rows(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Physical-form rows from a minimum-jerk + multisine movement at 1 kHz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 2) * 1e-3
    s = (t % 1.0) / 1.0
    x = 0.15 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    for f in rng.uniform(2, 15, 4):
        x = x + 1e-3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    x_next, x_prev = np.roll(x, -1), np.roll(x, 1)
    a = (x_next - 2 * x + x_prev) / 1e-6
    v = (x_next - x_prev) / 2e-3
    force = 1.2 * a + 20 * v + 200 * x + 0.05 * rng.standard_normal(t.size)
    reg = physical_regressor(time_s=t, position_m=x, force_n=force)
    ok = reg.valid
    return reg.phi[ok][:n], reg.y[ok][:n]


def best_time(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    phi, y = synthetic_rows(args.samples, args.seed)
    n = len(y)
    print(f"{n} samples, 3 parameters, best of {args.repeats}")
    print(f"{'variant':8s} {'run() [upd/s]':>14s} {'update() loop':>14s} {'run()+cond':>12s}")
    for key, cls in ESTIMATORS.items():
        tune = TUNING[key]
        t_run = best_time(lambda c=cls, g=tune: c(g).run(phi, y, conditioning=False), args.repeats)
        t_cond = best_time(lambda c=cls, g=tune: c(g).run(phi, y), args.repeats)

        def loop(c=cls, g=tune) -> None:  # type: ignore[no-untyped-def]
            est = c(g)
            for i in range(n):
                est.update(phi[i], y[i])

        t_upd = best_time(loop, args.repeats)
        print(f"{key:8s} {n / t_run:14.3g} {n / t_upd:14.3g} {n / t_cond:12.3g}")

    try:
        import padasip
    except ImportError:
        print("padasip not installed: pip install padasip  (comparison skipped)")
        return
    lam, p0 = 0.98, 1e4
    ours = ESTIMATORS["ff"](lam, p0=p0).run(phi, y, conditioning=False).theta

    def run_padasip() -> np.ndarray:
        filt = padasip.filters.FilterRLS(n=3, mu=lam, eps=1.0 / p0, w="zeros")
        _, _, w_before = filt.run(y, phi)
        return np.vstack([w_before[1:], filt.w])

    theirs = run_padasip()
    t_ours = best_time(
        lambda: ESTIMATORS["ff"](lam, p0=p0).run(phi, y, conditioning=False), args.repeats
    )
    t_pa = best_time(run_padasip, args.repeats)
    diff = np.max(np.abs(ours - theirs), axis=0)
    rel = diff / np.max(np.abs(ours), axis=0)
    print(
        f"padasip FilterRLS: {n / t_pa:.3g} upd/s; coopcarry ff: "
        f"{n / t_ours:.3g} upd/s; speed ratio {t_pa / t_ours:.1f}x"
    )
    print(f"max |difference| of estimates [m, c, k]: {diff} (relative {rel})")


if __name__ == "__main__":
    main()
