"""Learn a time-varying impedance schedule for one simulated subject with CMA-ES, through the
Gymnasium environment ``coopcarry/Carry-v0``, and test it on held-out seeds.

The subject is the bundled one (``s2``) leading the pull-and-back movements of Experiment 2 with
an internal model of a human-like partner (``human.feedforward.model = "human_like"``, the
activation lag anticipated): a leader that expects its partner to be heavily damped at onset
and compliant later.  The robot's impedance is a schedule on the law clock (the time since the
detected onset), with six parameters::

    at rest:        c = c_rest,                                 k = 0
    while moving:   c = c_inf + (c0 - c_inf) e^(-t/tau),        k = k0 e^(-t/tau)

CMA-ES (the ``cma`` package) maximises the environment's mean return over the training seeds;
the same optimiser with the same budget per parameter finds the best constant (c, k).  Both are
then run on held-out seeds beside the bundled constant (16 N s/m, 0) and proposed (100 -> 16
N s/m, 50 -> 0 N/m, tau = 0.09 s) models, as 100 Hz schedules through the same environment,
and reported with the return and the project's ranking metric,
``summary.velocity_error_fitted_mean`` (error to the minimum jerk fitted to the measured
motion).  Headless; about 6 minutes (``--quick``: seconds, for the tests)::

    pip install 'coopcarry[gym]'
    python examples/learn_impedance_schedule.py [--quick] [--out report.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The scenario: Experiment 2's default with a leader that expects a human-like partner, the
#: pull and the return of the protocol (the push half repeats them mirrored).
OVERRIDES: dict[str, Any] = {
    "human.feedforward.model": "human_like",
    "human.feedforward.anticipate_activation": True,
    "plan.movements": [
        {"to_m": 0.15, "duration_s": 1.0, "hold_s": 1.5},
        {"to_m": 0.0, "duration_s": 1.0, "hold_s": 1.0},
    ],
    "duration_s": 6.5,
}
QUICK_OVERRIDES: dict[str, Any] = {
    **OVERRIDES,
    "plan.movements": [{"to_m": 0.15, "duration_s": 1.0, "hold_s": 0.5}],
    "duration_s": 3.0,
}


class Schedule:
    """The six-parameter schedule as a policy of the environment's observation.

    Args:
        env: The environment (its action map).
        c_rest / c0 / c_inf: Damping at rest, at onset and late in a movement [N s/m].
        k0: Stiffness at onset [N/m] (it decays to 0 with ``tau``).
        tau_s: Time constant of both decays [s].
    """

    def __init__(self, env: Any, c_rest: float, c0: float, c_inf: float, k0: float,
                 tau_s: float) -> None:  # fmt: skip
        self.env, self.params = env, (c_rest, c0, c_inf, k0, tau_s)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        c_rest, c0, c_inf, k0, tau = self.params
        clock, moving = float(obs[3]), obs[4] > 0.5
        if not moving:
            return self.env.action_of(c_rest, 0.0)
        e = math.exp(-clock / tau)
        return self.env.action_of(c_inf + (c0 - c_inf) * e, k0 * e)

    def describe(self) -> str:
        c_rest, c0, c_inf, k0, tau = self.params
        return (f"rest c = {c_rest:.1f} N s/m; moving c = {c_inf:.1f} + ({c0:.1f} - {c_inf:.1f})"
                f" e^(-t/{tau:.3f} s) N s/m, k = {k0:.1f} e^(-t/{tau:.3f} s) N/m")  # fmt: skip


class Constant(Schedule):
    """A constant (c, k) in every state."""

    def __init__(self, env: Any, c: float, k: float) -> None:
        super().__init__(env, c, c, c, k, 1e9)
        self.ck = (c, k)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.env.action_of(*self.ck)

    def describe(self) -> str:
        return f"c = {self.ck[0]:.1f} N s/m, k = {self.ck[1]:.1f} N/m"


def episode(env: Any, policy: Callable[[np.ndarray], np.ndarray], seed: int) -> dict[str, Any]:
    """One episode: its return and the run's summary metrics (``None`` after a fault)."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        total += r
        if terminated or truncated:
            metrics = info.get("metrics")
            err = metrics["summary"]["velocity_error_fitted_mean"] if metrics else None
            return {"return": total, "fault": info.get("fault"),
                    "velocity_error_fitted_mean": err}  # fmt: skip


def _unit(x: float) -> float:
    """R -> (0, 1), smoothly: CMA-ES searches an unbounded space."""
    return 0.5 * (1.0 + math.tanh(x))


def schedule_of(env: Any, x: Sequence[float]) -> Schedule:
    """CMA-ES coordinates -> a schedule within the safety table (tau from 10 ms to 1 s)."""
    (c_lo, c_hi), (k_lo, k_hi) = env.damping_range_nspm, env.stiffness_range_npm
    c = [c_lo + _unit(v) * (c_hi - c_lo) for v in x[:3]]
    k0 = k_lo + _unit(x[3]) * (k_hi - k_lo)
    tau = 10.0 ** (-2.0 + 2.0 * _unit(x[4]))
    return Schedule(env, c[0], c[1], c[2], k0, tau)


def constant_of(env: Any, x: Sequence[float]) -> Constant:
    (c_lo, c_hi), (k_lo, k_hi) = env.damping_range_nspm, env.stiffness_range_npm
    return Constant(env, c_lo + _unit(x[0]) * (c_hi - c_lo), k_lo + _unit(x[1]) * (k_hi - k_lo))


def _start(env: Any, values: Sequence[float], ranges: Sequence[tuple[float, float]]) -> list[float]:
    """CMA-ES coordinates of physical starting values (the inverse of :func:`_unit` maps)."""
    out = []
    for v, (lo, hi) in zip(values, ranges, strict=True):
        u = min(max((v - lo) / (hi - lo), 1e-3), 1 - 1e-3)
        out.append(math.atanh(2.0 * u - 1.0))
    return out


def optimise(make: Callable[[Sequence[float]], Schedule], x0: Sequence[float], env: Any,
             seeds: Sequence[int], generations: int, popsize: int, rng_seed: int,
             log: Callable[[str], None]) -> tuple[Schedule, float, int]:  # fmt: skip
    """CMA-ES on the mean return over ``seeds``: the best policy, its mean return, episodes."""
    import cma

    es = cma.CMAEvolutionStrategy(list(x0), 0.5, {"popsize": popsize, "seed": rng_seed,
                                                  "verbose": -9})  # fmt: skip
    # The start itself is a candidate: the search never returns worse than where it began.
    best = (float(np.mean([episode(env, make(x0), s)["return"] for s in seeds])), list(x0))
    n = len(seeds)
    for g in range(generations):
        xs = es.ask()
        values = []
        for x in xs:
            policy = make(x)
            ret = float(np.mean([episode(env, policy, s)["return"] for s in seeds]))
            n += len(seeds)
            values.append(-ret)
            if ret > best[0]:
                best = (ret, x)
        es.tell(xs, values)
        log(f"  generation {g + 1}/{generations}: best mean return {best[0]:.5f}")
    return make(best[1]), best[0], n


def main(argv: list[str] | None = None) -> int:
    import gymnasium as gym

    import coopcarry.gym_env  # noqa: F401  (registers coopcarry/Carry-v0)

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="a seconds-long version (tests)")
    parser.add_argument("--out", type=Path, help="write the report as JSON")
    args = parser.parse_args(argv)
    quick = args.quick
    overrides = QUICK_OVERRIDES if quick else OVERRIDES
    env = gym.make("coopcarry/Carry-v0", scenario="exp2_proposed", overrides=overrides).unwrapped
    train, held_out = ((1,), (101, 102)) if quick else ((1, 2), (101, 102, 103, 104, 105, 106))
    gens, pop = (2, 4) if quick else (12, 8)
    t0 = time.perf_counter()

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    c_rng, k_rng = env.damping_range_nspm, env.stiffness_range_npm
    log(f"schedule (6 parameters, {gens} generations of {pop}, training seeds {train}):")
    # Start both searches from the paper's values (the proposed model; its constant model).
    u_tau = (math.log10(0.09) + 2.0) / 2.0  # tau = 10^(-2 + 2u): 0.09 s
    x_sched = _start(env, (100.0, 100.0, 16.0, 50.0), (c_rng, c_rng, c_rng, k_rng))
    x_sched.append(math.atanh(2.0 * u_tau - 1.0))
    learned, _, n_l = optimise(lambda x: schedule_of(env, x), x_sched, env, train, gens,
                                   pop, 1, log)  # fmt: skip
    log(f"best constant (2 parameters, same optimiser, {gens} generations of {pop}):")
    x_const = _start(env, (16.0, 0.5), (c_rng, k_rng))
    best_const, _, n_c = optimise(lambda x: constant_of(env, x), x_const, env, train, gens,
                                      pop, 1, log)  # fmt: skip
    candidates: dict[str, Schedule] = {
        "learned schedule": learned,
        "best constant (same optimiser)": best_const,
        "constant (paper: 16 N s/m, 0)": Constant(env, 16.0, 0.0),
        "proposed (paper, as a 100 Hz schedule)": Schedule(env, 100.0, 100.0, 16.0, 50.0, 0.09),
    }
    report: dict[str, Any] = {
        "held_out_seeds": list(held_out),
        "training_seeds": list(train),
        "episodes": {"schedule": n_l, "constant": n_c},
        "models": {},
    }
    for name, policy in candidates.items():
        runs = [episode(env, policy, s) for s in held_out]
        rets = np.array([r["return"] for r in runs])
        errs = np.array([r["velocity_error_fitted_mean"] for r in runs], dtype=float)
        report["models"][name] = {
            "policy": policy.describe(),
            "return_per_seed": rets.tolist(),
            "return_mean": float(rets.mean()),
            "velocity_error_fitted_mean_per_seed": errs.tolist(),
            "velocity_error_fitted_mean": float(np.mean(errs)),
            "faults": [r["fault"] for r in runs if r["fault"]],
        }
    lm, bm = (
        report["models"]["learned schedule"],
        report["models"]["best constant (same optimiser)"],
    )
    diff = np.array(lm["return_per_seed"]) - np.array(bm["return_per_seed"])
    report["learned_minus_best_constant"] = {
        "return_mean": float(diff.mean()),
        "seeds_where_learned_is_better": int((diff > 0).sum()),
        "seeds": len(diff),
    }
    report["wall_time_s"] = time.perf_counter() - t0
    print(f"held-out seeds {list(held_out)} (training seeds {list(train)}):")
    print(f"{'model':42s} {'return (mean)':>14s} {'velocity_error_fitted_mean':>27s}")
    for name, m in report["models"].items():
        print(f"{name:42s} {m['return_mean']:14.5f} {m['velocity_error_fitted_mean']:27.4f}")
        print(f"{'':42s} {m['policy']}")
    d = report["learned_minus_best_constant"]
    print(f"learned - best constant: return {d['return_mean']:+.5f} (better on "
          f"{d['seeds_where_learned_is_better']} of {d['seeds']} held-out seeds); "
          f"{report['wall_time_s']:.0f} s")  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
