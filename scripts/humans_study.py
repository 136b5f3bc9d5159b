"""Run the ranking studies of ``docs/humans.md`` and rewrite its measured tables.

Usage::

    python scripts/humans_study.py --out DIR [--seeds 10] [--write docs/humans.md]

Every study is a ``coopcarry sweep`` into ``DIR/<study>`` (a rerun resumes what is missing);
the tables are built from each study's ``stats.csv`` (per-condition means with 95 % intervals,
paired differences, the bootstrap ranking) and ``summary.csv``, and printed, or written between
the ``<!-- tables:begin`` and ``<!-- tables:end -->`` markers of the file given to ``--write``.
The headline table is printed for the README and the document's summary table.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

LAWS = ["proposed", "arbitrary", "constant", "velocity_switched", "damping_decay",
        "intention_damping"]  # fmt: skip
LAWS3 = LAWS[:3]
RANDOM = ["--set", "human.subject=random"]
OFC = ["--set", "human.leader.model=ofc"]
LEARN = ["--set", "human.leader.trials=8", "--set", "human.leader.adaptation.model=feedback_error"]


def _grid(laws: list[str]) -> list[str]:
    return ["--grid", "robot.impedance.law=[" + ",".join(f'"{x}"' for x in laws) + "]"]


def _ff(model: str) -> list[str]:
    return ["--set", f"human.feedforward.model={model}"]


def _partner(model: str) -> list[str]:
    return ["--set", f"human.leader.partner_model={model}"]


PAIR = [*RANDOM, "--set", "human.partner.subject=random"]

#: name: (scenario, arguments, executor)
STUDIES: dict[str, tuple[str, list[str], str]] = {
    "ep_none": ("exp2_proposed", [*_grid(LAWS), *RANDOM], "batch"),
    "ep_law": ("exp2_proposed", [*_grid(LAWS), *RANDOM, *_ff("robot_law")], "batch"),
    "ep_human_like": ("exp2_proposed", [*_grid(LAWS), *RANDOM, *_ff("human_like")], "process"),
    "ofc_none": ("exp2_proposed", [*_grid(LAWS), *RANDOM, *OFC, *_partner("none")], "process"),
    "ofc_human_like": (
        "exp2_proposed",
        [*_grid(LAWS), *RANDOM, *OFC, *_partner("human_like")],
        "process",
    ),
    "ofc_actual_law": (
        "exp2_proposed",
        [*_grid(LAWS), *RANDOM, *OFC, *_partner("actual_law")],
        "process",
    ),
    "alone_ep": ("exp2_human_alone", RANDOM, "batch"),
    "alone_ofc": ("exp2_human_alone", [*RANDOM, *OFC, *_partner("none")], "process"),
    "adapt_none": ("exp2_proposed", [*_grid(LAWS3), *RANDOM, *_ff("none"), *LEARN], "process"),
    "adapt_human_like": (
        "exp2_proposed",
        [*_grid(LAWS3), *RANDOM, *_ff("human_like"), *LEARN],
        "process",
    ),
    "pair_ep_none": ("exp2_human_pair", PAIR, "process"),
    "pair_ep_human_like": ("exp2_human_pair", [*PAIR, *_ff("human_like")], "process"),
    "pair_ofc_none": ("exp2_human_pair", [*PAIR, *OFC, *_partner("none")], "process"),
    "pair_ofc_human_like": ("exp2_human_pair", [*PAIR, *OFC, *_partner("human_like")], "process"),
}

#: (study, title, human-alone study, human-pair study)
LAW_TABLES = [
    ("ep_none", "equilibrium-point leader, no internal model (`feedforward.model = \"none\"`)",
     "alone_ep", "pair_ep_none"),
    ("ep_law", "equilibrium-point leader with the robot's law as its internal model "
     "(`feedforward.model = \"robot_law\"`, clocked from the felt response)", "alone_ep", None),
    ("ep_human_like", "equilibrium-point leader with a human-like schedule as its internal model "
     "(`feedforward.model = \"human_like\"`, clocked from the felt response)", "alone_ep",
     "pair_ep_human_like"),
    ("ofc_none", "OFC leader expecting the object alone (`leader.model = \"ofc\"`, "
     "`partner_model = \"none\"`)", "alone_ofc", "pair_ofc_none"),
    ("ofc_human_like", "OFC leader expecting a human-like partner (`partner_model = "
     "\"human_like\"`, the proposed schedule)", "alone_ofc", "pair_ofc_human_like"),
    ("ofc_actual_law", "OFC leader expecting the robot's actual law (`partner_model = "
     "\"actual_law\"`)", "alone_ofc", None),
]  # fmt: skip
ADAPT_TABLES = [
    ("adapt_none", "equilibrium-point leader, no internal model, learning over 8 trials "
     "(`adaptation.model = \"feedback_error\"`)"),
    ("adapt_human_like", "equilibrium-point leader with the human-like schedule as its internal "
     "model, learning over 8 trials"),
]  # fmt: skip
PAIRS = [
    ("pair_ep_none", "equilibrium point, no internal model"),
    ("pair_ep_human_like", "equilibrium point, human-like schedule"),
    ("pair_ofc_none", "OFC, expecting the object alone"),
    ("pair_ofc_human_like", "OFC, expecting a human-like partner"),
]
FIT = "velocity_error_fitted_mean"
PLAN = "velocity_rmse_vs_plan_mps"
REST = "rest_velocity_rms_max_mps"


def run_studies(out: Path, seeds: int, jobs: int) -> None:
    """Run (or resume) every study into ``out/<name>``."""
    for name, (scenario, args, executor) in STUDIES.items():
        cmd = [sys.executable, "-m", "coopcarry", "sweep", scenario, *args, "--seeds", str(seeds),
               "--logs", "none", "--executor", executor, "--out", str(out / name)]  # fmt: skip
        if executor == "process":
            cmd += ["--jobs", str(jobs)]
        print("$", " ".join(cmd[1:]), flush=True)
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if done.returncode != 0:
            tail = done.stderr.strip().splitlines()[-3:]
            raise SystemExit(f"{name}: sweep failed (exit {done.returncode}): {tail}")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


class Study:
    """One study's ``stats.csv`` and ``summary.csv``."""

    def __init__(self, folder: Path) -> None:
        self.stats = _rows(folder / "stats.csv")
        self.summary = _rows(folder / "summary.csv")

    def condition(self, metric: str, level: str | None = None) -> tuple[float, float, float, int]:
        """Mean, 95 % interval and n of ``metric`` at grid ``level`` (``None``: the only one)."""
        for r in self.stats:
            if r["kind"] != "condition" or r["metric"] != metric:
                continue
            if level is None or r["level"] == f"robot.impedance.law={level}":
                return float(r["mean"]), float(r["ci_low"]), float(r["ci_high"]), int(r["n"])
        raise KeyError(f"no condition row for {metric} at {level}")

    def stable(self, law: str) -> str:
        rows = [r for r in self.summary if r.get("robot.impedance.law") == law]
        ok = sum(r["status"] == "complete" for r in rows)
        return f"{ok}/{len(rows)}"

    def ranking(self, metric: str) -> tuple[str, float]:
        for r in self.stats:
            if r["kind"] == "ranking" and r["metric"] == metric:
                return r["order"], float(r["confidence"])
        raise KeyError(f"no ranking for {metric}")

    def paired(self, metric: str, a: str, b: str) -> tuple[float, float, float, float, float]:
        for r in self.stats:
            if (
                r["kind"] == "paired"
                and r["metric"] == metric
                and {r["level"], r["versus"]}
                == {
                    a,
                    b,
                }
            ):
                sign = 1.0 if r["level"] == a else -1.0
                lo, hi = sorted((sign * float(r["ci_low"]), sign * float(r["ci_high"])))
                better = float(r["a_better"]) if sign > 0 else 1.0 - float(r["a_better"])
                return sign * float(r["mean"]), lo, hi, float(r["p_value"]), better
        raise KeyError(f"no paired row {a} - {b} for {metric}")


def _best(order: str) -> str:
    """The first place of a ranking text (``a = b < c``: `a` = `b`, tied first), as code."""
    return " = ".join(f"`{name}`" for name in order.split(" < ")[0].split(" = "))


def _ci(m: tuple[float, float, float, int], fmt: str, scale: float = 1.0) -> str:
    return f"{m[0] * scale:{fmt}} [{m[1] * scale:{fmt}}, {m[2] * scale:{fmt}}]"


def _p(p: float) -> str:
    return f"{p:.2g}"


def _pairs_text(st: Study, metric: str, laws: list[str]) -> str:
    parts = []
    for a, b in (("proposed", "constant"), ("proposed", "arbitrary"), ("arbitrary", "constant")):
        if a in laws and b in laws:
            d, lo, hi, p, better = st.paired(metric, a, b)
            parts.append(f"{a} - {b}: {d:+.4f} [{lo:+.4f}, {hi:+.4f}], p = {_p(p)}, "
                         f"{a} better for {100 * better:.0f} % of subjects")  # fmt: skip
    return "; ".join(parts)


def tables(out: Path, seeds: int) -> tuple[str, list[tuple[str, dict[str, float], str]]]:
    """The markdown between the markers, and the rows of the summary table."""
    md: list[str] = []
    summary_rows: list[tuple[str, dict[str, float], str]] = []
    who = f"{seeds} random subjects, seeds 1-{seeds}"
    for name, title, alone, pair in LAW_TABLES:
        st, al = Study(out / name), Study(out / alone)
        md += [f"**{title}** ({who})", "",
               "| robot law | fitted-shape error, mean [95 % CI] | vs plan, mm/s [95 % CI] "
               "| stable |", "|---|---|---|---|"]  # fmt: skip
        row: dict[str, float] = {}
        for law in LAWS:
            f, v = st.condition(FIT, law), st.condition(PLAN, law)
            row[law] = f[0]
            md.append(f"| `{law}` | {_ci(f, '.4f')} | {_ci(v, '.1f', 1e3)} | {st.stable(law)} |")
        fa, va = al.condition(FIT), al.condition(PLAN)
        row["alone"] = fa[0]
        if pair is not None:
            row["pair"] = Study(out / pair).condition(FIT)[0]
        md.append(f"| human alone | {_ci(fa, '.4f')} | {_ci(va, '.1f', 1e3)} | — |")
        order, conf = st.ranking(FIT)
        md += ["", f"Ranking: {order} (the same order in {100 * conf:.0f} % of bootstrap "
               f"resamples). {_pairs_text(st, FIT, LAWS)}.", ""]  # fmt: skip
        summary_rows.append((name, row, f"{_best(order)} ({100 * conf:.0f} %)"))
    for name, title in ADAPT_TABLES:
        st = Study(out / name)
        md += [f"**{title}** ({who})", "",
               "| robot law | trial 1: fitted-shape error [95 % CI] | trial 8 | "
               "trial 1: vs plan, mm/s | trial 8 |", "|---|---|---|---|---|"]  # fmt: skip
        row = {}
        for law in LAWS3:
            f1, f8 = st.condition(f"trial1.{FIT}", law), st.condition(f"trial8.{FIT}", law)
            v1, v8 = st.condition(f"trial1.{PLAN}", law), st.condition(f"trial8.{PLAN}", law)
            row[law] = f8[0]
            md.append(f"| `{law}` | {_ci(f1, '.4f')} | {_ci(f8, '.4f')} | "
                      f"{_ci(v1, '.1f', 1e3)} | {_ci(v8, '.1f', 1e3)} |")  # fmt: skip
        md.append("")
        for trial in (1, 8):
            order, conf = st.ranking(f"trial{trial}.{FIT}")
            md += [f"Trial {trial}: {order} (the same order in {100 * conf:.0f} % of bootstrap "
                   f"resamples). {_pairs_text(st, f'trial{trial}.{FIT}', LAWS3)}.", ""]  # fmt: skip
        order, conf = st.ranking(f"trial8.{FIT}")
        summary_rows.append((name, row, f"{_best(order)} ({100 * conf:.0f} %)"))
    md += [f"**human-human reference (`exp2_human_pair`)** ({seeds} random leaders with {seeds} "
           f"random partners, seeds 1-{seeds})", "",
           "| leader | fitted-shape error, mean [95 % CI] | vs plan, mm/s [95 % CI] | "
           "rest velocity, mm/s [95 % CI] |", "|---|---|---|---|"]  # fmt: skip
    for name, title in PAIRS:
        st = Study(out / name)
        f, v, r = st.condition(FIT), st.condition(PLAN), st.condition(REST)
        md.append(f"| {title} | {_ci(f, '.3f')} | {_ci(v, '.1f', 1e3)} | {_ci(r, '.1f', 1e3)} |")
    md.append("")
    return "\n".join(md), summary_rows


def print_summary(rows: list[tuple[str, dict[str, float], str]]) -> None:
    print("| study | proposed | arbitrary | constant | human alone | human partner | first |")
    print("|---|---|---|---|---|---|---|")
    for name, row, first in rows:
        cells = [row.get(k) for k in ("proposed", "arbitrary", "constant", "alone", "pair")]
        best = min(v for v in cells[:3] if v is not None)
        txt = [("" if v is None else (f"**{v:.4f}**" if v == best and i < 3 else f"{v:.4g}"))
               for i, v in enumerate(cells)]  # fmt: skip
        print(f"| {name} | " + " | ".join(txt) + f" | {first} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--write", type=Path, help="rewrite the tables of this markdown file")
    ap.add_argument("--tables-only", action="store_true", help="do not run the sweeps")
    args = ap.parse_args(argv)
    if not args.tables_only:
        run_studies(args.out, args.seeds, args.jobs)
    md, rows = tables(args.out, args.seeds)
    if args.write is None:
        print(md)
    else:
        text = args.write.read_text()
        head, rest = text.split("<!-- tables:begin", 1)
        marker, _ = rest.split("\n", 1)
        _, tail = rest.split("<!-- tables:end -->", 1)
        args.write.write_text(f"{head}<!-- tables:begin{marker}\n\n{md}\n<!-- tables:end -->{tail}")
        print(f"wrote the tables of {args.write}")
    print_summary(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
