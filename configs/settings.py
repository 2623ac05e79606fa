"""A run setting declared once: default, type, allowed values, help, CLI flag, sweepability.

Each field of a config dataclass is declared with `setting(...)`, which returns a
`dataclasses.field` whose metadata holds a `Setting`. Everything else is derived by
walking `dataclasses.fields`: the type comes from the field's annotation, the
validation from the allowed range or choices, the command-line flag from the name
(train.py), and the tables other modules read (the sweepable floats, the published
settings, the baselines' settings, the earlier values of saved configs) are views
over the fields (configs/train.py). So adding a setting is one declaration.

A group of settings may live in its own frozen dataclass, held by a field declared with
`nested(...)` (TrainConfig.jsrl: JsrlConfig). The views here are flat: each nested setting is
named `<field>_<name>` (jsrl.stages is `jsrl_stages`), which is its CLI flag's name, the name
validation errors and overrides use, and its key in saved configs; `nest` and `replace` map flat
names onto the nested dataclasses, `value_of` and `flatten` read them back.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any

_KEY = "setting"  # the metadata key of a field's Setting
_NESTED = "nested"  # the metadata key of a field holding a settings dataclass (`nested`)


class _NoLegacy:
    """The `legacy` of a setting every saved config has (or reads at its default)."""

    def __repr__(self) -> str:
        return "NO_LEGACY"


NO_LEGACY = _NoLegacy()


@dataclasses.dataclass(frozen=True)
class Setting:
    """What a field declares besides its default (see `setting`)."""

    help: str
    range: tuple[float, float] | None = None
    choices: tuple | None = None
    check: Callable[[str, Any], None] | None = None
    sweepable: bool = False
    group: str = "run"
    flag: str | None = ""
    switch: Any = None
    cli_choices: bool = False
    flag_default: Any = None
    default_text: str | None = None
    allowed: str | Callable[[], str] | None = None
    choice_error: str | None = None
    legacy: Any = NO_LEGACY
    cli: dict | None = None
    from_flag: Callable[[Any], Any] | None = None
    aliases: tuple[str, ...] = ()


def setting(
    default: Any,
    *,
    help: str,
    range: tuple[float, float] | None = None,
    choices: tuple | None = None,
    check: Callable[[str, Any], None] | None = None,
    sweepable: bool = False,
    group: str = "run",
    flag: str | None = "",
    switch: Any = None,
    cli_choices: bool = False,
    flag_default: Any = None,
    default_text: str | None = None,
    allowed: str | Callable[[], str] | None = None,
    choice_error: str | None = None,
    legacy: Any = NO_LEGACY,
    cli: dict | None = None,
    from_flag: Callable[[Any], Any] | None = None,
    aliases: tuple[str, ...] = (),
) -> Any:
    """A dataclass field with its default and everything the CLI and validation need.

    range: closed [lo, hi] of a number; choices: the allowed values; check(name, value):
    raises ValueError for values neither describes (paths, block lists, sweep grids).
    sweepable: a float hyperparameter that travels as a pytree (vmapped by --sweep).
    group: the section of the CLI and of the derived tables ("run", "adapter", "evaluation",
    "published", "jsrl", "dppo"). flag: the CLI flag ("" derives --name-with-dashes, None: no
    flag); switch: a store_true flag that sets the field to this value. cli_choices: argparse
    refuses other values itself. flag_default: the flag's value when not given (None: the
    preset, task or default decides). default_text / allowed: --help's words for the default
    and the allowed values where they cannot be derived ("" leaves the allowed part out).
    choice_error: the error for a value outside `choices` ({name}, {value!r}, {allowed}).
    legacy: the value a saved config without this field ran with (configs/train.py
    LEGACY_VALUES). cli / from_flag: argparse keywords of an unusual flag and how its parsed
    value becomes the field's. aliases: earlier names of the flag, still accepted.
    """
    if range is not None and choices is not None:
        raise ValueError(f"setting(default={default!r}): give a range or choices, not both")
    meta = Setting(
        help=help,
        range=range,
        choices=choices,
        check=check,
        sweepable=sweepable,
        group=group,
        flag=flag,
        switch=switch,
        cli_choices=cli_choices,
        flag_default=flag_default,
        default_text=default_text,
        allowed=allowed,
        choice_error=choice_error,
        legacy=legacy,
        cli=cli,
        from_flag=from_flag,
        aliases=aliases,
    )
    return dataclasses.field(default=default, metadata={_KEY: meta})


def nested(cls) -> Any:
    """A field holding the settings dataclass `cls` (its default instance): each of its settings is
    named `<field>_<name>` in the flat views below (jsrl.stages is the setting jsrl_stages), and
    so on the command line, in validation errors, in overrides and in saved configs."""
    return dataclasses.field(default=cls(), metadata={_NESTED: cls})


@functools.cache
def _leaves(cls) -> dict[str, tuple[type, dataclasses.Field, tuple[str, ...]]]:
    """flat name -> (the dataclass declaring it, its field, its attribute path) of every setting of
    `cls`, nested dataclasses walked in declaration order (jsrl_stages -> (JsrlConfig, .., ('jsrl', 'stages')))."""
    out = {}
    for f in dataclasses.fields(cls):
        if _NESTED in f.metadata:
            for name, (owner, leaf, path) in _leaves(f.metadata[_NESTED]).items():
                out[f"{f.name}_{name}"] = (owner, leaf, (f.name, *path))
        elif _KEY in f.metadata:
            out[f.name] = (cls, f, (f.name,))
        else:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with setting(...) or nested(...)")
    return out


def _nested_fields(cls) -> dict[str, type]:
    """field name -> settings dataclass of the fields of `cls` declared with `nested`."""
    return {f.name: f.metadata[_NESTED] for f in dataclasses.fields(cls) if _NESTED in f.metadata}


@functools.cache
def settings_of(cls) -> dict[str, Setting]:
    """flat name -> Setting of every setting of `cls`, in declaration order (every field must have one)."""
    return {name: leaf.metadata[_KEY] for name, (_, leaf, _) in _leaves(cls).items()}


def _kind(hint) -> type:
    """The value type of an annotation (`str | None` -> str, `tuple[int, ...]` -> tuple)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return typing.get_origin(hint) or hint


@functools.cache
def kinds_of(cls) -> dict[str, type]:
    """flat name -> the value type of each setting, from its annotation (`str | None` -> str)."""
    return {name: _kind(typing.get_type_hints(owner)[leaf.name]) for name, (owner, leaf, _) in _leaves(cls).items()}


def defaults_of(cls) -> dict[str, Any]:
    """flat name -> the declared default of each setting."""
    return {name: leaf.default for name, (_, leaf, _) in _leaves(cls).items()}


def value_of(obj, name: str) -> Any:
    """The value of the setting `name` (a flat name: jsrl_stages reads obj.jsrl.stages)."""
    for attr in _leaves(type(obj))[name][2]:
        obj = getattr(obj, attr)
    return obj


def flatten(obj) -> dict[str, Any]:
    """flat name -> value of every setting of the dataclass instance `obj`, in declaration order."""
    return {name: value_of(obj, name) for name in _leaves(type(obj))}


def nest(cls, values: dict[str, Any]) -> dict[str, Any]:
    """Constructor keywords of `cls` from flat setting names: jsrl_stages=5 -> jsrl=JsrlConfig(stages=5).

    A nested field given whole (jsrl=JsrlConfig(...)) is the base its flat names change; without
    one they change its declared default. Other names pass through (the constructor refuses unknown ones).
    """
    leaves = _leaves(cls)
    out: dict[str, Any] = {}
    inner: dict[str, dict[str, Any]] = {}
    for name, v in values.items():
        path = leaves[name][2] if name in leaves else (name,)
        if len(path) == 1:
            out[name] = v
        else:
            inner.setdefault(path[0], {})[name[len(path[0]) + 1 :]] = v
    for field, sub in inner.items():
        sub_cls = _nested_fields(cls)[field]
        out[field] = dataclasses.replace(out.get(field, sub_cls()), **nest(sub_cls, sub))
    return out


def replace(obj, **values):
    """dataclasses.replace taking flat setting names: replace(cfg, jsrl_stages=5) changes cfg.jsrl.stages only."""
    bases = {field: getattr(obj, field) for field in _nested_fields(type(obj))}
    return dataclasses.replace(obj, **nest(type(obj), {**bases, **values}))


def allowed_text(s: Setting) -> str:
    """The allowed values in words: 'one of [...]', 'in [lo, hi]', or the declared text."""
    if s.allowed is not None:
        return s.allowed() if callable(s.allowed) else s.allowed
    if s.choices is not None:
        return f"one of {list(s.choices)}"
    if s.range is not None:
        return f"in [{s.range[0]}, {s.range[1]}]"
    return ""


def check_range(name: str, value, lo, hi, what: str = "") -> None:
    """ValueError naming the field, the value and the closed range it is outside of (NaN is)."""
    if not (lo <= value <= hi) or (isinstance(value, float) and math.isnan(value)):
        raise ValueError(f"{name}={value!r} is out of range: allowed [{lo}, {hi}]{what}")


def check_value(name: str, value: Any, kind: type, s: Setting) -> None:
    """Raise ValueError if `value` is not allowed for the field `name` of type `kind`."""
    if s.choices is not None:
        if value not in s.choices:
            template = s.choice_error or "{name}={value!r} is not allowed; allowed: {allowed}"
            raise ValueError(template.format(name=name, value=value, allowed=list(s.choices)))
    elif kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name}={value!r} must be True or False")
    elif s.range is not None:
        lo, hi = s.range
        number = (int,) if kind is int else (int, float)
        if isinstance(value, bool) or not isinstance(value, number):
            what = "an integer" if kind is int else "a number"
            raise ValueError(f"{name}={value!r} must be {what} in [{lo}, {hi}]")
        check_range(name, float(value) if s.sweepable else value, lo, hi)
    if s.check is not None:
        s.check(name, value)


def validate_fields(obj) -> None:
    """Check every setting of the dataclass instance `obj` (nested ones included) against its declaration."""
    kinds = kinds_of(type(obj))
    for name, s in settings_of(type(obj)).items():
        check_value(name, value_of(obj, name), kinds[name], s)
