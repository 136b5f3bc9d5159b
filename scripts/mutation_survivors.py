"""List every mutant of a mutation group that no test killed, with its change and its kind.

Usage::

    python scripts/mutation_survivors.py GROUP [--markdown]

Reads ``.mutation/GROUP/results-all.txt`` and mutmut's mutated sources under
``.mutation/GROUP/mutants/src`` (each mutant is a copy of its function, ``x_NAME__mutmut_N``,
beside the original ``x_NAME__mutmut_orig``), prints each survivor's changed lines and sorts
it into a kind by the change itself. The kinds named here are the changes that cannot alter
a result on any input the function accepts (or only by rounding): see ``KINDS``; every other
survivor is listed as ``other`` with its function, for a reason written by hand in
``docs/testing.md``.
"""

from __future__ import annotations

import argparse
import collections
import difflib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (kind, reason, predicate on the removed and added lines).
KINDS: list[tuple[str, str, object]] = []


def kind(name: str, reason: str):  # type: ignore[no-untyped-def]
    def deco(fn):  # type: ignore[no-untyped-def]
        KINDS.append((name, reason, fn))
        return fn

    return deco


@kind("einsum-case", "einsum subscripts in capitals: numpy reads them as the same contraction")
def _einsum(old: str, new: str) -> bool:
    return "einsum" in old and old.lower() == new.lower() and old != new


@kind("dtype", "dtype=float dropped or None on arrays that are float64 already")
def _dtype(old: str, new: str) -> bool:
    return "dtype=float" in old and new in (
        old.replace("dtype=float", "dtype=None"),
        re.sub(r",\s*dtype=float", ", ", old),
        re.sub(r",\s*dtype=float", "", old),
    )


@kind("zip-strict", "zip(strict=...) changed: the sequences have equal lengths by construction")
def _zip(old: str, new: str) -> bool:
    return "strict=True" in old and (
        old.replace("strict=True", "strict=False") == new
        or old.replace("strict=True", "strict=None") == new
        or re.sub(r",\s*strict=True", ", ", old) == new
        or re.sub(r"strict=True", "", old) == new
    )


@kind("ridge", "the 1e-12 ridge on a unit-scaled Gram matrix changed in sign: ~1e-12 relative")
def _ridge(old: str, new: str) -> bool:
    return "1e-12 * np.eye" in old and old.replace("+ 1e-12", "- 1e-12") == new


@kind(
    "zero-scale",
    "the stand-in scale of an all-zero column (1.0): any other value leaves that column zero",
)
def _scale(old: str, new: str) -> bool:
    return bool(re.search(r"\[(scale|d|sc) == 0\.0\] = 1\.0", old)) and old != new


@kind("numpy-default", "an argument equal to numpy's or scipy's default dropped or set to it")
def _default(old: str, new: str) -> bool:
    for arg in ("rcond=None", "full_matrices=False", 'method="bounded"'):
        dropped = re.sub(r",?\s*" + re.escape(arg), "", old).replace("( ", "(")
        if arg in old and (
            dropped == new.replace("( ", "(")
            or old.replace(arg, arg.split("=")[0] + "=None") == new
        ):
            return True
    return False


@kind("reshape-negative", "reshape(..., -2): numpy takes any negative size as the one to infer")
def _reshape(old: str, new: str) -> bool:
    return "reshape(" in old and new in (
        old.replace("reshape(-1", "reshape(-2"),
        old.replace(", -1)", ", -2)"),
    )


@kind(
    "finite-sum",
    "isfinite(a + b + ...) with a sign flipped: finite iff every term is (short of overflow)",
)
def _finite_sum(old: str, new: str) -> bool:
    a, b = re.search(r"isfinite\(([^()]*)\)", old), re.search(r"isfinite\(([^()]*)\)", new)
    if not (a and b) or old[: a.start()] != new[: b.start()] or old[a.end() :] != new[b.end() :]:
        return False
    x, y = a.group(1), b.group(1)
    return any(x[:i] + "-" + x[i + 1 :] == y for i, ch in enumerate(x) if ch == "+")


@kind("nan-like", "None written into a float array (np.full_like, item assignment): NaN")
def _nan_like(old: str, new: str) -> bool:
    return ("full_like(" in old and old.replace("np.nan)", "None)") == new) or (
        old.endswith("] = np.nan") and old.replace("= np.nan", "= None") == new
    )


@kind(
    "same-sample-time",
    "the sample time read from the second trial: the trials share one (the callers check it)",
)
def _same_period(old: str, new: str) -> bool:
    return "trials[0].sample_time_s" in old and old.replace("trials[0]", "trials[1]") == new


def functions(path: Path) -> dict[str, str]:
    """Every function of a mutated module by its mutmut name (the def and its indented body)."""
    lines = path.read_text().splitlines()
    out = {}
    pat = re.compile(r"^( *)def (x\S*?__mutmut_(?:\d+|orig))\(")
    for i, line in enumerate(lines):
        m = pat.match(line)
        if not m:
            continue
        indent = len(m.group(1))
        j = i + 1
        # The signature may span lines; the body is what is indented deeper than the def.
        while j < len(lines) and (
            not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent
            or lines[j].lstrip().startswith(")")
        ):  # fmt: skip
            j += 1
        out[m.group(2)] = "\n".join(lines[i:j])
    return out


def changed(orig: str, mutant: str) -> tuple[list[str], list[str]]:
    a = [ln.strip() for ln in orig.splitlines()[1:]]
    b = [ln.strip() for ln in mutant.splitlines()[1:]]
    minus, plus = [], []
    for op in difflib.ndiff(a, b):
        if op.startswith("- "):
            minus.append(op[2:])
        elif op.startswith("+ "):
            plus.append(op[2:])
    return minus, plus


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("group")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    work = ROOT / ".mutation" / args.group
    status = {}
    for line in (work / "results-all.txt").read_text().splitlines():
        if ": " in line:
            name, st = line.rsplit(": ", 1)
            status[name.strip()] = st.strip()
    survivors = sorted(n for n, s in status.items() if s in ("survived", "no tests", "not checked"))
    funcs: dict[str, str] = {}
    for p in (work / "mutants" / "src").rglob("*.py"):
        funcs.update(functions(p))
    by_kind: dict[str, list[tuple[str, str, str]]] = collections.defaultdict(list)
    for name in survivors:
        short = name.rsplit(".", 1)[-1]
        base = short.rsplit("__mutmut_", 1)[0]
        orig, mut = funcs.get(base + "__mutmut_orig"), funcs.get(short)
        if orig is None or mut is None:
            by_kind["other"].append((name, "?", "?"))
            continue
        minus, plus = changed(orig, mut)
        old, new = " / ".join(minus), " / ".join(plus)
        k = "other"
        if len(minus) == 1 and len(plus) == 1:
            for kname, _, pred in KINDS:
                if pred(minus[0], plus[0]):  # type: ignore[operator]
                    k = kname
                    break
        by_kind[k].append((name, old, new))
    reasons = {k: r for k, r, _ in KINDS}
    reasons["other"] = "see docs/testing.md, by function"
    order = [k for k, _, _ in KINDS] + ["other"]
    if args.markdown:
        print(f"# Surviving mutants of the `{args.group}` group\n")
        print(
            f"Generated by `python scripts/mutation_survivors.py {args.group} --markdown` "
            f"from the last run; {len(survivors)} in all.\n"
        )
    for k in order:
        rows = by_kind.get(k, [])
        if not rows:
            continue
        if args.markdown:
            print(f"## {k} ({len(rows)}): {reasons[k]}\n")
            for name, old, new in rows:
                fn = name.split(".", 2)[-1].rsplit("__mutmut_", 1)[0]
                print(f"- `{fn}` #{name.rsplit('_', 1)[-1]}: `{old}` → `{new}`")
            print()
        else:
            print(f"{k}: {len(rows)}")
    if not args.markdown:
        c = collections.Counter(
            n.rsplit(".", 1)[-1].rsplit("__mutmut_", 1)[0] for n, _, _ in by_kind.get("other", [])
        )
        for fn, n in c.most_common():
            print(f"  {n:4d} {fn}")


if __name__ == "__main__":
    main()
