"""Summarise the mutation groups of ``scripts/mutation.sh`` from mutmut's results.

Usage::

    python scripts/mutation_report.py [--markdown]

Reads ``.mutation/GROUP/results-all.txt`` (one ``name: status`` line per mutant, as
``mutmut results --all true`` prints them) and prints, per group and in all: mutants tried,
killed (a test failed), timed out (counted as killed: the mutant made a test hang), survived,
not checked (no test ran the mutated function: counted as surviving) and skipped, with the
score ``(killed + timeout) / (tried - skipped)``. ``--markdown`` prints the table
``docs/testing.md`` holds.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KILLED = {"killed", "timeout"}
SKIPPED = {"skipped"}


def read_group(path: Path) -> collections.Counter[str]:
    """Status counts of one group's ``results-all.txt``."""
    counts: collections.Counter[str] = collections.Counter()
    for line in path.read_text().splitlines():
        if ": " not in line:
            continue
        status = line.rsplit(": ", 1)[1].strip()
        counts[status] += 1
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    groups = sorted(p.parent.name for p in (ROOT / ".mutation").glob("*/results-all.txt"))
    if not groups:
        raise SystemExit("no results yet: run scripts/mutation.sh first")
    total: collections.Counter[str] = collections.Counter()
    rows = []
    for g in groups:
        c = read_group(ROOT / ".mutation" / g / "results-all.txt")
        total += c
        rows.append((g, c))
    rows.append(("all", total))
    if args.markdown:
        print("| group | tried | killed | timeout | survived | not checked | skipped | score |")
        print("|---|---|---|---|---|---|---|---|")
    for g, c in rows:
        tried = sum(c.values())
        tested = tried - sum(c[s] for s in SKIPPED)
        killed = sum(c[s] for s in KILLED)
        score = killed / tested if tested else float("nan")
        survived = c["survived"]
        unchecked = c["no tests"]
        other = {k: v for k, v in c.items() if k not in KILLED | SKIPPED | {"survived", "no tests"}}
        if args.markdown:
            print(f"| {g} | {tried} | {c['killed']} | {c['timeout']} | {survived} | {unchecked} "
                  f"| {c['skipped']} | {100 * score:.1f} % |")  # fmt: skip
        else:
            extra = f" other {other}" if other else ""
            print(f"{g:15s} tried {tried:5d}  killed {killed:5d}  survived {survived:4d}  "
                  f"not checked {unchecked:4d}  skipped {c['skipped']:3d}  score "
                  f"{100 * score:5.1f} %{extra}")  # fmt: skip


if __name__ == "__main__":
    main()
