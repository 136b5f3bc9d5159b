"""Study statistics against scipy's independent implementations and constructed cases."""

import math

import numpy as np
import pytest
from scipy import stats

from coopcarry.stats import mean_ci, paired, ranking
from coopcarry.sweep import study_statistics


def test_mean_ci_is_the_student_t_interval():
    x = np.array([0.031, 0.029, 0.035, 0.030, 0.033, 0.028])
    ci = mean_ci(x)
    want = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    assert (ci.low, ci.high) == pytest.approx(want, rel=1e-12)
    assert ci.n == 6 and ci.mean == pytest.approx(x.mean(), rel=1e-15)
    one = mean_ci([1.0, math.nan])
    assert one.n == 1 and one.mean == 1.0 and math.isnan(one.low)


def test_paired_matches_scipys_paired_t_test():
    rng = np.random.default_rng(7)
    subject = rng.normal(0.05, 0.01, 20)  # a large between-subject spread...
    a = subject + rng.normal(0.0, 0.001, 20)
    b = subject + 0.002 + rng.normal(0.0, 0.001, 20)  # ...and a small, consistent effect
    pc = paired("a", dict(enumerate(a)), "b", dict(enumerate(b)))
    ref = stats.ttest_rel(a, b)
    assert pc.p_value == pytest.approx(ref.pvalue, rel=1e-10)
    lo, hi = ref.confidence_interval(0.95)
    assert (pc.diff.low, pc.diff.high) == pytest.approx((lo, hi), rel=1e-10)
    assert pc.diff.high < 0.0  # pairing finds the effect...
    assert stats.ttest_ind(a, b).pvalue > 0.05  # ...that an unpaired test misses
    assert pc.a_better == pytest.approx(np.mean(a < b))


def test_paired_uses_only_common_blocks():
    pc = paired("a", {1: 1.0, 2: 2.0, 3: 5.0}, "b", {2: 1.0, 3: 3.0, 4: 9.0})
    assert pc.diff.n == 2 and pc.diff.mean == pytest.approx(1.5)


def test_ranking_and_its_confidence():
    rng = np.random.default_rng(1)
    blocks = range(30)
    clear = {
        "x": {k: 1.0 + 0.01 * rng.standard_normal() for k in blocks},
        "y": {k: 2.0 + 0.01 * rng.standard_normal() for k in blocks},
        "z": {k: 0.5 + 0.01 * rng.standard_normal() for k in blocks},
    }
    rk = ranking(clear)
    assert rk.order == ("z", "x", "y") and rk.confidence == 1.0 and rk.blocks == 30
    same = {"p": {k: rng.standard_normal() for k in blocks}}
    same["q"] = {k: rng.standard_normal() for k in blocks}
    r2 = ranking(same)
    assert 0.05 < r2.confidence < 0.95  # a coin toss is not a ranking
    assert ranking(same) == r2  # seeded: deterministic


def test_study_statistics_pairs_within_the_other_factors():
    rows = []
    for ff in ("none", "robot_law"):
        for law, base in (("proposed", 0.03), ("constant", 0.02)):
            for seed in (1, 2, 3):
                off = 0.01 if ff == "robot_law" else 0.0
                val = base + off + 0.001 * seed
                rows.append({"id": f"{ff}{law}{seed}", "law": law, "ff": ff, "seed": seed,
                             "status": "complete", "velocity_error_fitted_mean": val})  # fmt: skip
    rows.append({"id": "bad", "law": "proposed", "ff": "none", "seed": 4, "status": "failed"})
    table = study_statistics(rows, ["law", "ff"])
    pairs = [r for r in table if r["kind"] == "paired" and r["factor"] == "law"]
    assert {r["within"] for r in pairs} == {"ff=none", "ff=robot_law"}
    for r in pairs:
        assert r["n"] == 3 and r["mean"] == pytest.approx(0.01) and r["a_better"] == 0.0
    ranks = [r for r in table if r["kind"] == "ranking" and r["factor"] == "law"]
    assert all(r["order"] == "constant < proposed" for r in ranks)
    conds = [r for r in table if r["kind"] == "condition"]
    assert len(conds) == 4 and all(r["n"] == 3 for r in conds)


def test_a_pairing_key_pairs_instead_of_grouping():
    # Subjects as a grid key: law comparisons pair over (subject, seed), pooled over subjects.
    rows = []
    for subj, base in (("s1", 0.02), ("s2", 0.05), ("s3", 0.08)):  # large between-subject spread
        for seed in (1, 2):
            for law, off in (("proposed", 0.001), ("constant", 0.0)):
                rows.append({"id": f"{subj}{seed}{law}", "law": law, "human.subject": subj,
                             "seed": seed, "status": "complete",
                             "velocity_error_fitted_mean": base + off})  # fmt: skip
    table = study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"])
    pairs = [r for r in table if r["kind"] == "paired"]
    assert len(pairs) == 1 and pairs[0]["within"] == "all"
    assert pairs[0]["n"] == 3  # three humans: each subject's two seeds are one block
    assert pairs[0]["mean"] == pytest.approx(0.001) and pairs[0]["a_better"] == 0.0
    assert not any(r.get("factor") == "human.subject" for r in table)


def test_the_seeds_of_one_named_subject_every_run_shares_are_one_human():
    """human.subject not a grid key: a named subject (from the scenario or --set) makes every
    seed a trial of one human (n = 1: no interval, no test; counting seeds as humans gave a
    reviewer p = 7.7e-9 for five seeds of subject s2); a random subject is a human per seed."""
    rows = [{"id": f"{law}{seed}", "law": law, "seed": seed, "status": "complete",
             "velocity_error_fitted_mean": 0.02 + 0.001 * (law == "a") + 1e-4 * seed}
            for law in ("a", "b") for seed in (1, 2, 3, 4, 5)]  # fmt: skip
    paired = {s: [r for r in study_statistics(rows, ["law"], pair_keys=["human.subject"],
                                              subject=s) if r["kind"] == "paired"]
              for s in ("s2", "random", None)}  # fmt: skip
    assert paired["s2"][0]["n"] == 1 and paired["s2"][0]["mean"] == pytest.approx(0.001)
    assert paired["random"][0]["n"] == 5 and paired[None][0]["n"] == 5
    ranking = next(
        r for r in study_statistics(rows, ["law"], subject="s2") if r["kind"] == "ranking"
    )
    assert ranking["n"] == 1


def test_stability_fractions_and_ranking_flips():
    rows = []
    for mass in (0.1, 1.0):
        for law in ("proposed", "constant"):
            for seed in (1, 2):
                better = (law == "constant") == (mass == 1.0)  # the order flips with the mass
                rest = 0.02 if mass == 0.1 else 0.001
                rows.append({"id": f"{mass}{law}{seed}", "mass": mass, "law": law, "seed": seed,
                             "status": "complete", "reason": "",
                             "velocity_error_fitted_mean": 0.02 if better else 0.03,
                             "rest_velocity_rms_max_mps": rest})  # fmt: skip
    rows.append(
        {
            "id": "x",
            "mass": 1.0,
            "law": "proposed",
            "seed": 3,
            "status": "failed",
            "reason": "run failed: FloatingPointError: diverged",
        }
    )  # a fault: unstable
    rows.append(
        {
            "id": "y",
            "mass": 1.0,
            "law": "proposed",
            "seed": 4,
            "status": "failed",
            "reason": "human.subject: not a subject",
        }
    )  # did not validate: left out
    for seed, rest in ((5, math.nan), (6, math.nan)):  # no hold: rest not measured, left out
        rows.append({"id": f"h{seed}", "mass": 1.0, "law": "constant", "seed": seed,
                     "status": "complete", "reason": "", "velocity_error_fitted_mean": 0.02,
                     "rest_velocity_rms_max_mps": rest})  # fmt: skip
    rows.append({"id": "h7", "mass": 2.0, "law": "constant", "seed": 1, "status": "complete",
                 "velocity_error_fitted_mean": 0.02})  # fmt: skip
    table = study_statistics(rows, ["mass", "law"])
    stab = {r["level"]: (r["mean"], r["n"]) for r in table if r["kind"] == "stability"}
    assert "mass=2.0, law=constant" not in stab  # nothing measured: no verdict
    # Perturbed: the completed runs moved in their holds, so no condition with one gets a
    # verdict (not "UNSTABLE in 100 % of 1 run" from its one fault); one that only faulted does.
    faulted = {"id": "z", "mass": 3.0, "law": "constant", "seed": 1, "status": "failed",
               "reason": "run failed: FloatingPointError: diverged"}  # fmt: skip
    perturbed = study_statistics([*rows, faulted], ["mass", "law"], perturbation="multisine")
    stab_p = {r["level"]: (r["mean"], r["n"]) for r in perturbed if r["kind"] == "stability"}
    assert stab_p == {"mass=3.0, law=constant": (0.0, 1)}
    assert stab["mass=0.1, law=proposed"] == (0.0, 2)  # residual motion above 5 mm/s
    assert stab["mass=1.0, law=constant"] == (1.0, 2)
    assert stab["mass=1.0, law=proposed"] == (2 / 3, 3)  # one fault among three runs
    flips = [r for r in table if r["kind"] == "ranking_flips" and r["factor"] == "law"]
    assert len(flips) == 1 and "proposed < constant" in flips[0]["order"]
    assert "constant < proposed" in flips[0]["order"]


def _all_nan(*xs):
    return all(isinstance(x, float) and math.isnan(x) for x in xs)


def test_an_interval_of_no_value_or_one_value_says_what_it_cannot_know():
    none = mean_ci([math.nan, math.inf])
    assert none.n == 0 and _all_nan(none.mean, none.low, none.high, none.sd)
    one = mean_ci([2.5])
    assert one.n == 1 and one.mean == 2.5 and _all_nan(one.low, one.high, one.sd)
    two = mean_ci([1.0, 3.0])  # the smallest sample with a spread: t(0.975, 1) = 12.706
    assert two.sd == pytest.approx(math.sqrt(2.0)) and two.high - two.mean == pytest.approx(
        12.7062047 * 1.0, rel=1e-7
    )


def test_the_coverage_asked_for_is_the_coverage_given():
    x = np.array([0.031, 0.029, 0.035, 0.030, 0.033, 0.028])
    ci = mean_ci(x, 0.9)
    want = stats.t.interval(0.9, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    assert (ci.low, ci.high) == pytest.approx(want, rel=1e-12)
    y = x + np.array([0.004, -0.001, 0.002, 0.003, 0.0, 0.001])
    pc = paired("x", dict(enumerate(x)), "y", dict(enumerate(y)), confidence=0.9)
    lo, hi = stats.ttest_rel(x, y).confidence_interval(0.9)
    assert (pc.diff.low, pc.diff.high) == pytest.approx((lo, hi), rel=1e-10)


def test_paired_at_the_smallest_samples():
    two = paired("a", {1: 1.0, 2: 2.0}, "b", {1: 1.5, 2: 2.1})  # two pairs: a t-test exists
    assert two.a == "a" and two.b == "b"
    assert two.p_value == pytest.approx(stats.ttest_rel([1.0, 2.0], [1.5, 2.1]).pvalue, rel=1e-10)
    one = paired("a", {1: 1.0}, "b", {1: 2.0})  # one pair: a difference, no test
    assert one.diff.n == 1 and one.diff.mean == -1.0 and _all_nan(one.p_value)
    flat = paired("a", {1: 1.0, 2: 2.0}, "b", {1: 1.5, 2: 2.5})  # no spread: no test
    assert flat.diff.mean == pytest.approx(-0.5) and _all_nan(flat.p_value)
    empty = paired("a", {1: 1.0}, "b", {2: 1.0})
    assert empty.diff.n == 0 and _all_nan(empty.p_value, empty.a_better)


def test_a_tie_is_not_a_win():
    pc = paired("a", {1: 1.0, 2: 2.0, 3: 3.0, 4: 4.0}, "b", {1: 1.0, 2: 2.0, 3: 3.5, 4: 3.0})
    assert pc.a_better == 0.25  # block 3 only; blocks 1 and 2 are ties, block 4 a loss


def test_a_ranking_without_blocks_or_levels_is_empty_not_an_error():
    empty = ranking({})
    assert empty.order == () and empty.means == () and empty.blocks == 0
    assert _all_nan(empty.confidence)
    assert empty.tied == () and empty.text == ""
    apart = ranking({"a": {1: 1.0}, "b": {2: 2.0}})  # no block in common
    assert apart.order == ("a", "b") and apart.blocks == 0
    assert apart.tied == (False,) and apart.text == "a < b"  # names in their order, no tie
    assert _all_nan(*apart.means, apart.confidence)


def test_one_level_is_ranked_with_certainty():
    rk = ranking({"only": {1: 0.3, 2: 0.5}})
    assert rk.order == ("only",) and rk.means == pytest.approx((0.4,)) and rk.confidence == 1.0
    two = ranking({"a": {1: 0.0, 2: 0.1}, "b": {1: 1.0, 2: 1.1}})  # two blocks: resampled
    assert two.order == ("a", "b") and two.confidence == 1.0 and two.blocks == 2


def test_a_ranking_uses_the_blocks_every_level_has_with_a_finite_value():
    rk = ranking({"a": {1: 1.0, 2: 1.0, 3: 9.0}, "b": {1: 2.0, 2: math.nan, 3: 2.0, 4: 0.0}})
    assert rk.blocks == 2 and rk.order == ("b", "a")  # blocks 1 and 3: means 2.0 and 5.0
    assert rk.means == pytest.approx((2.0, 5.0))


def test_tied_levels_are_ranked_equal_and_stay_equal_in_every_resample():
    # A factor that does not change the metric: equal values on every block.
    same = {k: float(k) for k in range(5)}
    rk = ranking({"first": same, "second": dict(same), "worse": {k: k + 1.0 for k in range(5)}})
    assert rk.order == ("first", "second", "worse") and rk.tied == (True, False)
    assert rk.text == "first = second < worse" and rk.confidence == 1.0


def test_equal_means_of_different_values_are_a_tie_that_resamples_break():
    # Means 2.0 and 2.0 from blocks that disagree: the tie holds in a resample iff it draws
    # blocks 0 and 1 once each (then both means are 2.0 again): probability 1/2.
    rk = ranking({"a": {0: 1.0, 1: 3.0}, "b": {0: 3.0, 1: 1.0}}, seed=1)
    assert rk.tied == (True,) and rk.text == "a = b"
    assert rk.confidence == pytest.approx(0.5, abs=4.0 * math.sqrt(0.25 / 2000))
    strict = ranking({"a": {0: 1.0, 1: 3.0}, "b": {0: 3.0, 1: 1.5}}, seed=1)  # means 2 < 2.25
    assert strict.tied == (False,) and strict.text == "a < b"


def test_the_bootstrap_draws_every_block():
    # b beats a on blocks 1 and 2; a loses by far on block 0, which alone makes b < a overall.
    # The order b < a holds in a resample iff block 0 is drawn at least once: 1 - (2/3)^3.
    rk = ranking({"a": {0: 100.0, 1: 0.0, 2: 0.0}, "b": {0: 0.0, 1: 1.0, 2: 1.0}}, seed=3)
    assert rk.order == ("b", "a")
    p = 1.0 - (2.0 / 3.0) ** 3
    assert rk.confidence == pytest.approx(p, abs=4.0 * math.sqrt(p * (1 - p) / 2000))


def _law_rows(subjects, seeds, value, *, failed=()):
    rows = []
    for subj in subjects:
        for seed in seeds:
            for law in ("a", "b"):
                ok = (subj, seed, law) not in failed
                rows.append({"id": f"{subj}{seed}{law}", "law": law, "human.subject": subj,
                             "seed": seed, "status": "complete" if ok else "failed",
                             "velocity_error_fitted_mean": value(subj, seed, law)})  # fmt: skip
    return rows


def _pair(table):
    (pc,) = [r for r in table if r["kind"] == "paired" and r["metric"] == RANKING]
    (rk,) = [r for r in table if r["kind"] == "ranking" and r["metric"] == RANKING]
    return pc, rk


RANKING = "velocity_error_fitted_mean"


def test_a_named_subjects_seeds_are_one_human_and_a_random_subjects_are_many():
    # Law a beats b by 0.002 for s1 and s2 and loses by 0.001 for s3, the same in every seed
    # (plus a little trial noise): three humans, however many seeds.
    rng = np.random.default_rng(5)
    effect = {"s1": -0.002, "s2": -0.002, "s3": 0.001}
    noise = {(s, k, law): 1e-5 * rng.standard_normal() for s in effect for k in range(1, 11)
             for law in "ab"}  # fmt: skip

    def value(subj, seed, law):
        return 0.03 + (effect[subj] if law == "a" else 0.0) + noise[(subj, seed, law)]

    rows = _law_rows(effect, range(1, 11), value)
    pc, rk = _pair(study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"]))
    per_subject = [np.mean([value(s, k, "a") - value(s, k, "b") for k in range(1, 11)])
                   for s in effect]  # fmt: skip
    ref = stats.ttest_rel(per_subject, np.zeros(3))
    assert pc["n"] == 3 and pc["mean"] == pytest.approx(np.mean(per_subject), rel=1e-12)
    assert pc["p_value"] == pytest.approx(ref.pvalue, rel=1e-9) and pc["p_value"] > 0.05
    assert pc["a_better"] == pytest.approx(2 / 3)  # two humans of three
    assert rk["n"] == 3
    # The same numbers as random subjects: each seed is its own human (30 of them).
    rnd = [{**r, "human.subject": "random"} for r in _law_rows(effect, range(1, 11), value)]
    for r in rnd:
        r["seed"] = 100 * list(effect).index(r["id"][:2]) + r["seed"]  # 30 distinct seeds
    pc_r, rk_r = _pair(study_statistics(rnd, ["law", "human.subject"],
                                        pair_keys=["human.subject"]))  # fmt: skip
    assert pc_r["n"] == 30 and rk_r["n"] == 30


def test_a_humans_mean_is_over_the_trials_both_laws_completed():
    # s1's seed 2 failed under law b: law a's seed 2 must not enter s1's mean either.
    def value(subj, seed, law):
        return {1: 0.01, 2: 0.05, 3: 0.02}[seed] + (0.001 if law == "a" else 0.0)

    rows = _law_rows(["s1", "s2"], [1, 2, 3], value, failed={("s1", 2, "b")})
    pc, _ = _pair(study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"]))
    assert pc["n"] == 2 and pc["mean"] == pytest.approx(0.001, rel=1e-9)
    assert pc["ci_high"] - pc["ci_low"] == pytest.approx(0.0, abs=1e-12)  # no spread left


def test_metrics_some_rows_lack_are_compared_where_they_exist():
    rows = _law_rows(["s1"], [1, 2, 3], lambda s, k, law: 0.01 * k + (law == "a") * 0.001)
    for r in rows:
        if r["seed"] == 3:
            r["trial1.velocity_error_fitted_mean"] = 0.5 if r["law"] == "a" else 0.4
    table = study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"])
    trial = [r for r in table if r["metric"] == "trial1.velocity_error_fitted_mean"]
    paired_trial = [r for r in trial if r["kind"] == "paired"]
    assert len(paired_trial) == 1 and paired_trial[0]["n"] == 1
    assert paired_trial[0]["mean"] == pytest.approx(0.1)
    assert {r["n"] for r in trial if r["kind"] == "condition"} == {1}


def test_the_printed_report_says_when_one_pair_or_block_cannot_give_an_interval():
    from coopcarry.sweep import report

    rows = _law_rows(["s1"], [1], lambda s, k, law: 0.02 if law == "a" else 0.03)
    text = report(study_statistics(rows, ["law", "human.subject"]), [])
    assert "a - b: -0.01 (1 pair: no interval, no test)" in text
    assert "a < b (1 block: no confidence)" in text
    assert "nan" not in text
    one = ranking({"a": {1: 0.02}, "b": {1: 0.03}})
    assert one.order == ("a", "b") and math.isnan(one.confidence) and one.blocks == 1


def test_a_ranking_averages_each_human_over_the_trials_every_level_has():
    # Law c lost s1's seed 2, where law a did very badly: no level's s1 may count seed 2.
    vals = {("a", "s1", 1): 0.010, ("a", "s1", 2): 0.900, ("a", "s2", 1): 0.010,
            ("a", "s2", 2): 0.010, ("b", "s1", 1): 0.020, ("b", "s1", 2): 0.020,
            ("b", "s2", 1): 0.020, ("b", "s2", 2): 0.020, ("c", "s1", 1): 0.030,
            ("c", "s2", 1): 0.030, ("c", "s2", 2): 0.030}  # fmt: skip
    rows = [{"id": f"{law}{s}{k}", "law": law, "human.subject": s, "seed": k,
             "status": "complete", "velocity_error_fitted_mean": v}
            for (law, s, k), v in vals.items()]  # fmt: skip
    table = study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"])
    (rk,) = [r for r in table if r["kind"] == "ranking" and r["metric"] == RANKING]
    assert rk["order"] == "a < b < c" and rk["n"] == 2


def test_a_factor_that_does_not_change_the_metric_is_reported_as_a_tie():
    from coopcarry.sweep import report

    # Laws a and b give the same value for every subject and seed (a parameter the law ignores).
    rows = _law_rows(["s1", "s2", "s3"], [1, 2], lambda s, k, law: 0.01 * int(s[1]) + 0.001 * k)
    table = study_statistics(rows, ["law", "human.subject"], pair_keys=["human.subject"])
    (rk,) = [r for r in table if r["kind"] == "ranking" and r["metric"] == RANKING]
    assert rk["order"] == "a = b" and rk["confidence"] == 1.0 and rk["n"] == 3
    assert "a = b (same order in 100 % of bootstrap resamples, 3 blocks)" in report(table, [])


def test_a_strict_step_must_stay_strict_in_a_resample():
    # b > a on block 1 only: the resample keeps a < b unless it draws block 0 twice (1/4).
    rk = ranking({"a": {0: 1.0, 1: 2.0}, "b": {0: 1.0, 1: 3.0}}, seed=1)
    assert rk.text == "a < b" and rk.tied == (False,)
    assert rk.confidence == pytest.approx(0.75, abs=4.0 * math.sqrt(0.1875 / 2000))


@pytest.mark.parametrize(
    "names", [("a", "b", "c", "d"), ("a", "c", "b", "d"), ("d", "c", "b", "a")]
)
def test_ties_are_found_after_sorting_and_listed_by_name(names):
    hi, lo = {k: k + 1.0 for k in range(4)}, {k: float(k) for k in range(4)}
    values = {"a": hi, "b": hi, "c": lo, "d": lo}
    rk = ranking({n: values[n] for n in names})
    assert rk.text == "c = d < a = b" and rk.tied == (True, False, True)
    assert rk.means == pytest.approx((1.5, 1.5, 2.5, 2.5)) and rk.confidence == 1.0
    assert rk.strictly_before() == {("c", "a"), ("c", "b"), ("d", "a"), ("d", "b")}


def test_a_mean_one_bit_apart_is_not_a_tie():
    base = {k: 0.01 * (k + 1) for k in range(4)}
    rk = ranking({"a": base, "b": {k: math.nextafter(v, 1.0) for k, v in base.items()}})
    assert rk.text == "a < b" and rk.tied == (False,)


def test_a_tie_that_becomes_strict_or_reads_in_another_order_is_no_flip():
    # Laws a and b tie for every human under ff=x; under ff=y law a lost s1's run, and under
    # ff=z b is worse: no combination orders them b < a, so nothing flips.
    rows = []
    for ff in ("x", "y", "z"):
        for subj in ("s1", "s2", "s3"):
            for law in ("b", "a") if ff == "y" else ("a", "b"):
                ok = not (ff == "y" and subj == "s1" and law == "a")
                v = 0.01 * int(subj[1]) + (0.005 if ff == "z" and law == "b" else 0.0)
                rows.append({"id": f"{ff}{subj}{law}", "law": law, "ff": ff, "human.subject": subj,
                             "seed": 1, "status": "complete" if ok else "failed",
                             "velocity_error_fitted_mean": v})  # fmt: skip
    table = study_statistics(rows, ["law", "ff", "human.subject"], pair_keys=["human.subject"])
    ranks = [r for r in table if r["kind"] == "ranking" and r["metric"] == RANKING]
    orders = {r["within"]: r["order"] for r in ranks if r["factor"] == "law"}
    assert orders == {"ff=x": "a = b", "ff=y": "a = b", "ff=z": "a < b"}
    assert not [r for r in table if r["kind"] == "ranking_flips" and r["factor"] == "law"]
    # ... while b < a under ff=x against a < b under ff=z is a flip, listed with every order.
    for r in rows:
        if r["ff"] == "x" and r["law"] == "a":
            r["velocity_error_fitted_mean"] += 0.002
    table = study_statistics(rows, ["law", "ff", "human.subject"], pair_keys=["human.subject"])
    (flip,) = [r for r in table if r["kind"] == "ranking_flips" and r["factor"] == "law"]
    assert flip["order"] == "[ff=x] b < a | [ff=y] a = b | [ff=z] a < b" and flip["n"] == 3
