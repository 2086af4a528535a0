"""One parameter framework, for the planning methods (common/methods.py), SCoTT and the robot.

A parameter struct is a frozen dataclass of `Params` whose fields are declared with
`param(default, help, lo=, hi=, unit=)`: every value is checked on construction, and
`Struct.from_dict(raw)` reads a mapping of wire names (from a selector, a message or CLI
flags) into it, naming the bad entry.  `params_of(Struct)` lists the declarations (`Param`):
the CLI's flags, the web view's forms and the docs come from them.

Two ways to read a value, chosen by the struct:
- default: a number or its text ("0.2", from a selector or a flag), checked against each bound
  ("must be >= 0");
- `strict = True` (the robot's, read from a message's JSON): the value must already have the
  field's type, and a bad one is told the field's whole range ("must be a number in [0.01, 2]
  (m/s)"); `Struct.typed(selector)` reads selector text into those types first.

>>> @dataclasses.dataclass(frozen=True)
... class Demo(Params):
...     label: ClassVar[str] = "a demo"
...     speed: float = param(0.3, "top speed", lo=0.0, lo_open=True, hi=2.0, unit="m/s")
>>> Demo(speed="0.5").speed, params_of(Demo)[0].unit
(0.5, 'm/s')
>>> Demo(speed=0)
Traceback (most recent call last):
...
common.errors.InputError: parameter 'speed' of a demo must be > 0, got 0
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, ClassVar, Mapping

from common.errors import InputError

_TYPES = {"float": float, "int": int, "bool": bool, "str": str}


def param(default, help: str, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
          wire: str | None = None, choices: tuple | None = None, unit: str = ""):
    """A parameter field: default, help, range [lo, hi] ((lo, hi] with lo_open), its wire name and unit."""
    return dataclasses.field(default=default, metadata={"help": help, "lo": lo, "hi": hi, "lo_open": lo_open,
                                                        "wire": wire, "choices": choices, "unit": unit})


def number(text: str, what: str) -> float:
    """A finite number from a selector's text; InputError("bad_param") naming `what` otherwise.

    >>> number("0.5", "parameter 'threshold'")
    0.5
    >>> number("x", "parameter 'threshold'")
    Traceback (most recent call last):
    ...
    common.errors.InputError: parameter 'threshold' must be a number, got 'x'
    """
    try:
        value = float(text)
    except ValueError:
        raise InputError("bad_param", f"{what} must be a number, got '{text}'") from None
    if not math.isfinite(value):
        raise InputError("bad_param", f"{what} must be finite, got '{text}'")
    return value


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter as users see it: its wire name, field, type, default, range, help and unit."""
    name: str
    field: str
    type: type
    default: Any
    help: str
    lo: float | None
    hi: float | None
    lo_open: bool
    choices: tuple | None
    unit: str = ""

    def check(self, value, where: str, *, strict: bool = False):
        """`value` converted and range-checked; `where` names it in the error ("parameter 'x' of N-WA*").

        `strict`: the value must already have the parameter's type (no text).

        >>> p = Param("max_speed", "max_speed", float, 0.3, "v_max", 0.01, 2.0, False, None, "m/s")
        >>> p.check("1", "parameter 'max_speed'"), p.check(1, "parameter 'max_speed'", strict=True)
        (1.0, 1.0)
        >>> p.check("1", "robot parameter 'max_speed'", strict=True)
        Traceback (most recent call last):
        ...
        common.errors.InputError: robot parameter 'max_speed' must be a number in [0.01, 2] (m/s), got '1'
        """
        if self.choices is not None:
            if (strict and not isinstance(value, str)) or str(value) not in self.choices:
                raise InputError("bad_param", f"{where} must be one of {', '.join(self.choices)}, got {value!r}")
            return str(value)
        if self.type is str:
            if not isinstance(value, str):
                raise InputError("bad_param", f"{where} must be text, got {value!r}")
            return value
        if self.type is bool:
            if strict or isinstance(value, bool):
                if not isinstance(value, bool):
                    raise InputError("bad_param", f"{where} must be true or false, got {value!r}")
                return value
            text = str(value).lower()
            if text not in ("true", "false", "1", "0"):
                raise InputError("bad_param", f"{where} must be true or false, got {value!r}")
            return text in ("true", "1")
        return self._strict(value, where) if strict else self._number(value, where)

    def _number(self, value, where: str):
        try:
            number = float(value) if isinstance(value, str) else value
            ok = not isinstance(number, bool) and isinstance(number, (int, float)) and math.isfinite(number)
        except ValueError:
            ok = False
        if not ok:
            raise InputError("bad_param", f"{where} must be a finite number, got {value!r}")
        if self.type is int and not float(number).is_integer():
            raise InputError("bad_param", f"{where} must be a whole number, got {value!r}")
        if self.lo is not None and (number <= self.lo if self.lo_open else number < self.lo):
            raise InputError("bad_param", f"{where} must be {'>' if self.lo_open else '>='} {self.lo:g}, got {value!r}")
        if self.hi is not None and number > self.hi:
            raise InputError("bad_param", f"{where} must be <= {self.hi:g}, got {value!r}")
        return int(number) if self.type is int else float(number)

    def _strict(self, value, where: str):
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if self.type is int:
            ok = ok and float(value).is_integer()
        if not (ok and math.isfinite(value) and self.within(value)):
            what = "a whole number" if self.type is int else "a number"
            unit = f" ({self.unit})" if self.unit else ""
            raise InputError("bad_param", f"{where} must be {what}{self.bounds()}{unit}, got {value!r}")
        return int(value) if self.type is int else float(value)

    def within(self, value) -> bool:
        """Whether a number lies in the parameter's range."""
        low = self.lo is None or (value > self.lo if self.lo_open else value >= self.lo)
        return low and (self.hi is None or value <= self.hi)

    def bounds(self) -> str:
        """The range as text: " in [lo, hi]", " in (lo, hi]", " >= lo", " <= hi" or ""."""
        if self.lo is not None and self.hi is not None:
            return f" in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"
        if self.lo is not None:
            return f" {'>' if self.lo_open else '>='} {self.lo:g}"
        return "" if self.hi is None else f" <= {self.hi:g}"


def params_of(cls) -> tuple[Param, ...]:
    """The parameters a parameter dataclass declares with `param()` (other fields are the struct's own)."""
    out = []
    for f in dataclasses.fields(cls):
        m = f.metadata
        if "help" not in m:  # not declared with param(): the struct checks and reads it itself
            continue
        kind = f.type if isinstance(f.type, type) else _TYPES[str(f.type)]
        out.append(Param(m.get("wire") or f.name, f.name, kind, f.default, m.get("help", ""), m.get("lo"),
                         m.get("hi"), bool(m.get("lo_open")), m.get("choices"), m.get("unit") or ""))
    return tuple(out)


class Params:
    """Base of every parameter struct: each field is checked against its declaration on construction.

    >>> from common.methods import NWAStarParams
    >>> NWAStarParams(eps=0)
    Traceback (most recent call last):
    ...
    common.errors.InputError: parameter 'eps' of N-WA* must be > 0, got 0
    """

    label: ClassVar[str] = "a method"  # who the parameters belong to, in error messages
    strict: ClassVar[bool] = False     # values must already have their field's type (no text)

    @classmethod
    def where(cls, name: str) -> str:
        """How an error message names parameter `name` (a wire name)."""
        return f"parameter '{name}' of {cls.label}"

    def __post_init__(self):
        for p in params_of(type(self)):
            object.__setattr__(self, p.field, p.check(getattr(self, p.field), self.where(p.name), strict=self.strict))

    @classmethod
    def from_dict(cls, raw: Mapping | None = None):
        """The struct from a mapping of wire names (text values accepted); unknown names refused."""
        known = {p.name: p for p in params_of(cls)}
        unknown = sorted(set(raw or {}) - set(known))
        if unknown:
            raise InputError("bad_param", f"unknown parameter(s) {', '.join(unknown)} "
                             f"(known: {', '.join(known) or 'none'})")
        return cls(**{known[k].field: v for k, v in (raw or {}).items()})

    @classmethod
    def typed(cls, raw: Mapping[str, str]) -> dict:
        """Selector text as the parameters' types, by wire name; the ranges are checked on construction.

        A name the struct does not know is read as a number (construction refuses it by name).

        >>> from common.robot.params import RobotParams
        >>> RobotParams.typed({"max_speed": "1", "seed": "7", "lidar": "true", "other": "2"})
        {'max_speed': 1.0, 'seed': 7, 'lidar': True, 'other': 2.0}
        """
        known = {p.name: p for p in params_of(cls)}
        out = {}
        for name, text in raw.items():
            p = known.get(name)
            if p is not None and (p.type is str or p.choices is not None):
                out[name] = text
            elif p is not None and p.type is bool:
                if text not in ("true", "false"):
                    raise InputError("bad_param", f"{cls.where(name)} must be true or false, got '{text}'")
                out[name] = text == "true"
            else:
                value = number(text, f"parameter '{name}'")
                out[name] = int(value) if p is not None and p.type is int and value.is_integer() else value
        return out

    def to_dict(self) -> dict:
        """The parameters by wire name, plain values."""
        return {p.name: getattr(self, p.field) for p in params_of(type(self))}

