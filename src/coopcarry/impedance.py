"""Robot impedance laws and their registry: damping c [N s/m] and stiffness k [N/m] of eq. 12.

Eq. 12 of Rahman et al. (1999): ``f = m x'' + c x' + k x``.  A law maps

* ``t_s``: time on the law's clock [s] (0 at the detected movement onset),
* ``x_m``: position from the onset origin [m],
* ``v_mps``: velocity [m/s],
* ``f_n``: the controller's human-force estimate [N],

to ``(c_nspm, k_npm)``.  Each argument is a float, or an array of shape ``(N,)`` for N carries
evaluated together; the result has the same form.  The virtual mass ``m`` [kg] is constant and
lives in the admittance.  Time-only schedules ignore ``x_m``, ``v_mps`` and ``f_n``; state-dependent
laws (velocity-switched damping, force-rate laws) use them.

**Registry.**  Laws are selected by name (scenario key ``robot.impedance.law``) from one registry
that holds the built-in laws and plug-ins alike: :func:`register_law` in-process, or the
entry-point group ``coopcarry.laws`` for installed packages.  A law class is constructed with the
keyword arguments of its sub-table ``[robot.impedance.NAME]``, validated as strictly as every other
scenario key: the parameters are read from the class's signature (type annotations, defaults,
and ``typing.Annotated[float, pydantic.Field(ge=..., description=...)]`` constraints) or from a
pydantic model given as ``params=``.  ``ValueError`` raised by the constructor becomes a scenario
error naming the sub-table.

The paper publishes only: constant model c = 16 N s/m, k = 0; rest state c = 100 N s/m, k = 0
(Fig. 15); the proposed model is high at onset and ~0 (its lowest values, c = 16) after 0.4 s
(Fig. 12); the arbitrary model goes from high to low within 0.2 s (Fig. 13).  The decay law and
the peak stiffness are illustrative [I] (``docs/design.md``, section 2).
"""

from __future__ import annotations

import bisect
import dataclasses
import inspect
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, create_model

FloatOrArray = Any
"""A float, or a float64 array of shape ``(N,)``."""

NonNeg = Annotated[float, Field(ge=0.0)]
#: A list of non-negative numbers from TOML, stored as a tuple.
NonNegList = Annotated[Sequence[NonNeg], AfterValidator(tuple)]


@runtime_checkable
class ImpedanceLaw(Protocol):
    """What the controller needs of a law (see the module docstring for the arguments)."""

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        """Damping [N s/m] and stiffness [N/m]."""
        ...


def uses_rest_state(law: object) -> bool:
    """Whether the controller's rest state (Fig. 15) applies between a law's movements.

    A law opts out with a class attribute ``uses_rest_state = False`` (the constant law, which is
    constant by definition).
    """
    return bool(getattr(law, "uses_rest_state", True))


def _init_values(obj: Any) -> tuple[Any, ...]:
    """The constructor arguments of a law dataclass, in order (for pickling)."""
    return tuple(getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init)


def exponential_decay(t_s: ArrayLike, tau_s: float) -> NDArray[np.float64]:
    """``e^(-t/tau)`` for ``t >= 0`` and 1 before: the shape of the proposed model [-]."""
    t = np.asarray(t_s, dtype=float)
    return np.exp(-np.maximum(t, 0.0) / tau_s)


def exponential_schedule(
    t_s: FloatOrArray, start: float, final: float, tau_s: float
) -> FloatOrArray:
    """``final + (start - final) e^(-t/tau)`` (``start`` before ``t = 0``): the one formula.

    Plain floats take a ``math`` path (the 1 kHz loop evaluates it three times per tick); arrays
    broadcast.
    """
    if isinstance(t_s, float | int):
        e = math.exp(-t_s / tau_s) if t_s > 0.0 else 1.0
        return final + (start - final) * e
    return final + (start - final) * exponential_decay(t_s, tau_s)


class _FloatFastPath:
    """A built-in law's float path as one closure set on the instance (the 1 kHz loop calls it
    three times per tick), and pickling that rebuilds the instance from its fields."""

    def _use_fast_path(self, cls: type, fast: Callable[..., tuple[Any, Any]]) -> None:
        # Only on the class itself: a subclass's own damping_stiffness must not be shadowed.
        if type(self).damping_stiffness is cls.damping_stiffness:  # type: ignore[attr-defined]
            object.__setattr__(self, "damping_stiffness", fast)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # The closure is not picklable; __post_init__ remakes it from the fields.
        return type(self), _init_values(self)


@dataclass(frozen=True)
class ConstantLaw(_FloatFastPath):
    """Constant impedance (paper: c = 16 N s/m, k = 0, the lowest values of the proposed model).

    Attributes:
        damping_nspm: Damping [N s/m].
        stiffness_npm: Stiffness [N/m].
    """

    damping_nspm: Annotated[float, Field(gt=0.0, description="damping [P: 16]")] = 16.0
    stiffness_npm: Annotated[float, Field(ge=0.0, description="stiffness [P: 0]")] = 0.0
    uses_rest_state: typing.ClassVar[bool] = False

    def __post_init__(self) -> None:
        c, k = self.damping_nspm, self.stiffness_npm
        ones = np.ones

        def fast(t_s: Any, x_m: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
            if t_s.__class__ is float:  # the 1 kHz path: no numpy, no isinstance chain
                return c, k
            o = ones(np.shape(t_s))
            return c * o, k * o

        self._use_fast_path(ConstantLaw, fast)

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        if isinstance(t_s, float | int):
            return self.damping_nspm, self.stiffness_npm
        ones = np.ones(np.shape(t_s))
        return self.damping_nspm * ones, self.stiffness_npm * ones

    @property
    def damping_floor_nspm(self) -> float:
        """Lowest damping the law ever gives [N s/m]."""
        return self.damping_nspm


Shape = Literal["exponential", "linear", "table"]


@dataclass(frozen=True)
class ScheduleLaw(_FloatFastPath):
    """A time-only schedule from onset values to final values: the proposed and arbitrary models.

    ``shape``:

    * ``exponential``: ``c(t) = c_inf + (c0 - c_inf) e^(-t/tau)``, the same for ``k``;
    * ``linear``: a ramp from the onset values to the final values, reached at ``ramp_s``
      (Fig. 13's shape);
    * ``table``: piecewise linear through ``(time_s, damping_nspm, stiffness_npm)``, held
      constant outside the table.

    Attributes:
        shape: ``exponential``, ``linear`` or ``table``.
        c0_nspm: Damping at onset [N s/m].
        c_inf_nspm: Final damping [N s/m].
        k0_npm: Stiffness at onset [N/m].
        k_inf_npm: Final stiffness [N/m].
        tau_s: Time constant of ``exponential`` [s].
        ramp_s: Duration of ``linear`` [s].
        time_s: Times since onset of ``table`` [s], strictly increasing, >= 2 points.
        damping_nspm: Damping at each ``time_s`` [N s/m].
        stiffness_npm: Stiffness at each ``time_s`` [N/m].
    """

    shape: Annotated[Shape, Field(description="schedule form")] = "exponential"
    c0_nspm: Annotated[
        float, Field(ge=0.0, description="damping at onset [I: the rest damping, 100]")
    ] = 100.0
    c_inf_nspm: Annotated[float, Field(ge=0.0, description="final damping [P: 16]")] = 16.0
    k0_npm: Annotated[float, Field(ge=0.0, description="stiffness at onset [I]")] = 50.0
    k_inf_npm: Annotated[float, Field(ge=0.0, description="final stiffness [P: ~0]")] = 0.0
    tau_s: Annotated[
        float, Field(gt=0.0, description="exponential: time constant [I]; < 2 % left at 0.4 s")
    ] = 0.09
    ramp_s: Annotated[float, Field(gt=0.0, description="linear: ramp duration [P: 0.2]")] = 0.2
    time_s: Annotated[NonNegList, Field(description="table: times since onset")] = ()
    damping_nspm: Annotated[NonNegList, Field(description="table: damping")] = ()
    stiffness_npm: Annotated[NonNegList, Field(description="table: stiffness")] = ()
    _fn: Callable[..., tuple[Any, Any]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("time_s", "damping_nspm", "stiffness_npm"):  # lists from TOML -> tuples
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        if self.shape == "table":
            n = len(self.time_s)
            if n < 2:
                raise ValueError("shape = 'table' needs >= 2 points in time_s")
            if len(self.damping_nspm) != n or len(self.stiffness_npm) != n:
                raise ValueError("time_s, damping_nspm and stiffness_npm must have the same length")
            if any(b <= a for a, b in zip(self.time_s, self.time_s[1:], strict=False)):
                raise ValueError("time_s must be strictly increasing")
        fns = {"exponential": self._exponential, "linear": self._linear, "table": self._table}
        if self.shape not in fns:
            raise ValueError(f"unknown shape {self.shape!r}; valid: {', '.join(fns)}")
        object.__setattr__(self, "_fn", fns[self.shape])
        if self.shape == "exponential":
            # The 1 kHz path, evaluated three times per tick: one closure, one exp, plain floats
            # (the same formula as exponential_schedule; tests check the two agree).
            c0, ci, k0, ki, tau = (
                self.c0_nspm,
                self.c_inf_nspm,
                self.k0_npm,
                self.k_inf_npm,
                self.tau_s,
            )
            dc, dk, exp, general = c0 - ci, k0 - ki, math.exp, self._exponential

            def fast(t_s: Any, x_m: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
                if t_s.__class__ is float:
                    e = exp(-t_s / tau) if t_s > 0.0 else 1.0
                    return ci + dc * e, ki + dk * e
                return general(t_s)

            self._use_fast_path(ScheduleLaw, fast)

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        return self._fn(t_s)

    @property
    def damping_floor_nspm(self) -> float:
        """Lowest damping the schedule ever gives [N s/m]."""
        if self.shape == "table":
            return min(self.damping_nspm)
        return min(self.c0_nspm, self.c_inf_nspm)

    def _exponential(self, t: FloatOrArray) -> tuple[FloatOrArray, FloatOrArray]:
        return (
            exponential_schedule(t, self.c0_nspm, self.c_inf_nspm, self.tau_s),
            exponential_schedule(t, self.k0_npm, self.k_inf_npm, self.tau_s),
        )

    def _linear(self, t: FloatOrArray) -> tuple[FloatOrArray, FloatOrArray]:
        s: Any = (
            min(max(t / self.ramp_s, 0.0), 1.0)
            if isinstance(t, float | int)
            else np.clip(np.asarray(t, dtype=float) / self.ramp_s, 0.0, 1.0)
        )
        return (
            self.c0_nspm + (self.c_inf_nspm - self.c0_nspm) * s,
            self.k0_npm + (self.k_inf_npm - self.k0_npm) * s,
        )

    def _table(self, t: FloatOrArray) -> tuple[FloatOrArray, FloatOrArray]:
        ts, cs, ks = self.time_s, self.damping_nspm, self.stiffness_npm
        if not isinstance(t, float | int):
            tt = np.asarray(t, dtype=float)
            return np.interp(tt, ts, cs), np.interp(tt, ts, ks)
        if t <= ts[0]:
            return cs[0], ks[0]
        if t >= ts[-1]:
            return cs[-1], ks[-1]
        i = bisect.bisect_right(ts, t) - 1
        w = (t - ts[i]) / (ts[i + 1] - ts[i])
        return cs[i] + w * (cs[i + 1] - cs[i]), ks[i] + w * (ks[i + 1] - ks[i])


def evaluate(law: ImpedanceLaw, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A law's ``(c, k)`` over times since onset ``t_s`` [s], at rest (``x = v = f = 0``).

    For plots, logs and the leader's internal model; goes through the array path of the law.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    zeros = np.zeros_like(t)
    c, k = law.damping_stiffness(t, zeros, zeros, zeros)
    return np.broadcast_to(np.asarray(c, float), t.shape), np.broadcast_to(
        np.asarray(k, float), t.shape
    )


# ---------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LawEntry:
    """A registered law: its class and the validated model of its scenario sub-table.

    Attributes:
        name: Registry name (``robot.impedance.law``).
        cls: The class, constructed with the sub-table's keys as keyword arguments.
        params: pydantic model of the sub-table (strict, frozen, no unknown keys, finite).
        doc: One line shown in docs and errors.
    """

    name: str
    cls: type
    params: type[BaseModel]
    doc: str = ""

    def build(self, values: Mapping[str, Any] | BaseModel | None = None) -> Any:
        """Construct the law from a sub-table (validated here if it is a plain mapping).

        Raises:
            pydantic.ValidationError: The sub-table breaks a parameter rule.
            ValueError: The constructor rejected the combination of values.
        """
        model = (
            values if isinstance(values, BaseModel) else self.params.model_validate(values or {})
        )
        return self.cls(**{k: getattr(model, k) for k in type(model).model_fields})


_PARAMS_CONFIG = ConfigDict(
    extra="forbid", frozen=True, strict=True, allow_inf_nan=False, validate_default=True
)


def params_model(
    cls: type, *, name: str, defaults: Mapping[str, Any] | None = None
) -> type[BaseModel]:
    """The pydantic model of a law class's constructor (annotations, defaults, constraints)."""
    defaults = dict(defaults or {})
    try:
        # A dataclass's annotations live on the class (and its bases, in their own modules);
        # a plain class declares them on __init__.
        target = cls if dataclasses.is_dataclass(cls) else getattr(cls, "__init__")  # noqa: B009
        hints = typing.get_type_hints(target, include_extras=True)
    except Exception as exc:  # unresolvable annotations
        raise TypeError(f"law {name!r}: cannot read the parameter annotations: {exc}") from None
    fields: dict[str, Any] = {}
    for pname, p in inspect.signature(cls).parameters.items():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise TypeError(f"law {name!r}: *args/**kwargs cannot be declared as scenario keys")
        if pname not in hints:
            raise TypeError(
                f"law {name!r}: parameter {pname!r} needs a type annotation (the scenario "
                "sub-table is validated against it)"
            )
        default = defaults.pop(pname, p.default)
        fields[pname] = (
            _lists_for_tuples(hints[pname]),
            ... if default is inspect.Parameter.empty else default,
        )
    if defaults:
        raise TypeError(f"law {name!r}: defaults for unknown parameters {sorted(defaults)}")
    model = create_model(f"{cls.__name__}Params_{name}", __config__=_PARAMS_CONFIG, **fields)
    return typing.cast(type[BaseModel], model)


def _lists_for_tuples(annotation: Any) -> Any:
    """A ``tuple[...]`` annotation (possibly inside ``Annotated``) that also takes the list TOML
    gives, as a tuple; any other annotation as it is.

    The parameter models are strict, and strict pydantic takes only tuples for a tuple field.
    """
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        inner, *meta = typing.get_args(annotation)
        return Annotated[(_lists_for_tuples(inner), *meta)]
    if origin is tuple:
        return Annotated[annotation, BeforeValidator(_list_to_tuple)]
    return annotation


def _list_to_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


_REGISTRY: dict[str, LawEntry] = {}
_ENTRY_POINTS_LOADED = False
ENTRY_POINT_GROUP = "coopcarry.laws"


def register_law(
    name: str,
    cls: type,
    *,
    params: type[BaseModel] | None = None,
    defaults: Mapping[str, Any] | None = None,
    doc: str | None = None,
    replace: bool = False,
) -> LawEntry:
    """Register a law class under ``name`` (``robot.impedance.law = NAME``).

    Args:
        name: Law name; also the sub-table ``[robot.impedance.NAME]`` of its parameters.
        cls: A class whose instances provide ``damping_stiffness(t_s, x_m, v_mps, f_n)``.
        params: pydantic model of the sub-table; by default built from ``cls``'s signature.
        defaults: Defaults that replace those of the signature (one class, several laws).
        doc: One-line description (default: the first line of the class docstring).
        replace: Allow replacing an existing registration.

    Raises:
        ValueError: ``name`` is taken or not a valid TOML bare key.
        TypeError: ``cls`` lacks ``damping_stiffness`` or an annotation.
    """
    if not name.isidentifier() or name in ("law", "virtual_mass_kg", "rest"):
        raise ValueError(f"invalid law name {name!r} (a Python identifier, not law/rest/...)")
    if name in _REGISTRY and not replace:
        raise ValueError(f"law {name!r} is already registered (pass replace=True)")
    if not callable(getattr(cls, "damping_stiffness", None)):
        raise TypeError(f"law {name!r}: {cls!r} has no damping_stiffness(t_s, x_m, v_mps, f_n)")
    model = params or params_model(cls, name=name, defaults=defaults)
    text = doc if doc is not None else (inspect.getdoc(cls) or "").split("\n", 1)[0]
    entry = LawEntry(name, cls, model, text)
    _REGISTRY[name] = entry
    return entry


def _load_entry_points() -> None:
    """Register the laws of installed packages (entry-point group ``coopcarry.laws``), once."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        try:
            register_law(ep.name, ep.load())
        except Exception as exc:  # one broken plug-in must not take the others down
            _ENTRY_POINT_ERRORS[ep.name] = f"{ep.value}: {type(exc).__name__}: {exc}"


#: Plug-ins of installed packages that failed to load: name -> what went wrong.
_ENTRY_POINT_ERRORS: dict[str, str] = {}


def registered_laws() -> dict[str, LawEntry]:
    """Every registered law (built-in, in-process and installed plug-ins), by name."""
    _load_entry_points()
    return dict(_REGISTRY)


def broken_law(name: str) -> str | None:
    """Why the installed plug-in law ``name`` failed to load, or ``None``."""
    registered_laws()
    return _ENTRY_POINT_ERRORS.get(name)


def law_entry(name: str) -> LawEntry:
    """The registered law ``name``.

    Raises:
        KeyError: Not registered (the message lists the valid names).
    """
    laws = registered_laws()
    if name not in laws:
        broken = _ENTRY_POINT_ERRORS.get(name)
        if broken is not None:
            raise KeyError(f"impedance law {name!r} is installed but failed to load ({broken})")
        raise KeyError(f"unknown impedance law {name!r}; valid: {', '.join(sorted(laws))}")
    return laws[name]


def make_law(name: str, params: Mapping[str, Any] | None = None) -> Any:
    """Build the registered law ``name`` from a parameter mapping (validated)."""
    return law_entry(name).build(params)


#: The built-in laws, registered like plug-ins.
BUILTIN_LAWS = ("constant", "proposed", "arbitrary")
register_law("constant", ConstantLaw, doc="constant impedance: the paper's constant model")
register_law("proposed", ScheduleLaw, doc="the paper's proposed time-varying model (Fig. 12)")
register_law(
    "arbitrary",
    ScheduleLaw,
    defaults={"shape": "linear"},
    doc="the paper's arbitrary model: high to low within 0.2 s (Fig. 13)",
)

# The published comparison laws register themselves in the same registry (they build on the
# helpers above, hence the import at the end).
from . import comparison_laws as _comparison_laws  # noqa: E402,F401
