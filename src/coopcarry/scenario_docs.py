"""The key table of ``scenarios/README.md``, generated from the scenario schema.

The schema (:mod:`coopcarry.scenario` and the built-in laws' parameters in
:mod:`coopcarry.impedance`) is the only place a key, its default, unit, range and meaning live;
``python -m coopcarry.scenario_docs --write scenarios/README.md`` rewrites the table between the
markers, and a test fails when the file and the schema drift apart.
"""

from __future__ import annotations

import argparse
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from .comparison_laws import COMPARISON_LAWS
from .impedance import BUILTIN_LAWS, law_entry
from .scenario import ImpedanceSpec, Scenario

BEGIN = "<!-- keys:begin (generated from the schema: python -m coopcarry.scenario_docs) -->"
END = "<!-- keys:end -->"


def _sub_model(info: FieldInfo) -> type[BaseModel] | None:
    ann = info.annotation
    for a in (ann, *typing.get_args(ann)):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    if isinstance(v, float):
        return f"`{v:g}`"
    if isinstance(v, list | tuple):
        return "`[" + ", ".join(_fmt(x).strip("`") for x in v) + "]`"
    return f"`{v}`"


def _range(info: FieldInfo) -> str:
    lo = hi = None
    lo_open = hi_open = False
    for meta in info.metadata:
        for name, attr in (("ge", "ge"), ("gt", "gt"), ("le", "le"), ("lt", "lt")):
            value = getattr(meta, attr, None)
            if value is None:
                continue
            if name in ("ge", "gt"):
                lo, lo_open = value, name == "gt"
            else:
                hi, hi_open = value, name == "lt"
    ann = info.annotation
    if typing.get_origin(ann) is typing.Literal:
        return " / ".join(f"`{a}`" for a in typing.get_args(ann))
    if lo is None and hi is None:
        inner = [a for a in typing.get_args(ann) if typing.get_origin(a) is typing.Annotated]
        for a in inner:  # list[Annotated[float, Field(gt=...)]]
            sub = FieldInfo.from_annotation(a)
            r = _range(sub)
            if r:
                return "each " + r
        return ""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_s = "−∞" if lo is None else f"{lo:g}"
    hi_s = "∞" if hi is None else ("2^63 − 1" if hi == 2**63 - 1 else f"{hi:g}")
    if hi is None:
        return f"{'>' if lo_open else '≥'} {lo_s}"
    if lo is None:
        return f"{'<' if hi_open else '≤'} {hi_s}"
    return f"{left}{lo_s}, {hi_s}{right}"


def _rows(model: type[BaseModel], prefix: str) -> Iterator[tuple[str, str, str, str, str]]:
    for name, info in model.model_fields.items():
        if info.exclude:
            continue
        key = f"{prefix}{name}"
        sub = _sub_model(info)
        if sub is not None and typing.get_origin(info.annotation) is not list:
            yield from _rows(sub, f"{key}.")
            continue
        if info.is_required():
            default = "required"
        elif info.default_factory is not None:
            value = info.default_factory()  # type: ignore[call-arg]
            default = "see below" if sub is not None else _fmt(value)
        else:
            default = "unset (the subject's)" if info.default is None else _fmt(info.default)
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        unit = str(extra.get("unit", ""))
        yield key, default, unit, _range(info), info.description or ""
        if sub is not None:  # a list of tables: document an entry's keys
            yield from _rows(sub, f"{key}[].")


def key_table() -> str:
    """Markdown table of every scenario key (built-in and comparison law sub-tables included)."""
    lines = [
        "| key | default | unit | range | meaning |",
        "|---|---|---|---|---|",
    ]
    for key, default, unit, rng, doc in _rows(Scenario, ""):
        lines.append(f"| `{key}` | {default} | {unit} | {rng} | {_cell(doc)} |")
        if key == "robot.impedance.rest.stiffness_npm":
            for law in (*BUILTIN_LAWS, *COMPARISON_LAWS):
                entry = law_entry(law)
                for lk, ld, lu, lr, ldoc in _rows(entry.params, f"robot.impedance.{law}."):
                    lines.append(f"| `{lk}` | {ld} | {lu or _unit(lk)} | {lr} | {_cell(ldoc)} |")
    return "\n".join(lines)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _unit(key: str) -> str:
    for suffix, unit in (
        ("_nspm", "N s/m"), ("_npm", "N/m"), ("_mps", "m/s"), ("_spm", "s/m"), ("_s", "s")
    ):  # fmt: skip
        if key.endswith(suffix):
            return unit
    return ""


def render(readme: str) -> str:
    """``readme`` with the table between the markers replaced by :func:`key_table`."""
    if BEGIN not in readme or END not in readme:
        raise ValueError("the key-table markers are missing")
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{key_table()}\n{END}{tail}"


def main() -> None:
    ap = argparse.ArgumentParser(description="print or rewrite the scenario key table")
    ap.add_argument("--write", metavar="README", help="rewrite the table in this file")
    args = ap.parse_args()
    if args.write:
        p = Path(args.write)
        p.write_text(render(p.read_text()))
        print(f"wrote the key table into {p}")
    else:
        print(key_table())


_ = ImpedanceSpec  # the table of [robot.impedance] also lists the law sub-tables

if __name__ == "__main__":
    main()
