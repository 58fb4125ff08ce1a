"""The command line's value types and the options generated from settings dataclasses.

Each type checks its value before any work starts, so that bad input is one line naming the value
(click's usage error, exit 2). `ConfigCommand` gives a command one option per field of some
dataclasses (`knot train`'s settings: train.TrainConfig and sac.SACConfig): the option is the
field's name (--reward-goal, --hidden, --sequential-update/--no-sequential-update), its default is
the field's default and its help is the field's docstring, so each setting has exactly one home.
"""
from __future__ import annotations

import math

import click

import util


class Parsed(click.ParamType):
    """A click type from one of util's parsers: its ValueError becomes click's one-line usage error."""

    def __init__(self, name: str, parse, **kw):
        self.name, self.parse, self.kw = name, parse, kw

    def convert(self, value, param, ctx):
        if not isinstance(value, str):
            return value
        try:
            return self.parse(value, **self.kw)
        except ValueError as e:
            self.fail(str(e), param, ctx)


SEED = click.IntRange(0, util.MAX_SEED)
SEEDS = Parsed("seeds", util.parse_seeds)
DURATION = Parsed("duration", util.parse_duration, need_unit=True)  # `10` could be seconds or minutes
WIDTHS = Parsed("ints", util.parse_widths)
# simulator workers: 1..4 x this machine's cores; up to 256 where the command also takes --address
# (it then checks the local bound itself, `_local_workers`)
WORKERS = Parsed("integer", util.parse_workers)
CLUSTER_WORKERS = Parsed("integer", util.parse_workers, cluster=True)
# planner's EXECUTORS, SEARCHES and default search, spelled here so that start-up does not load
# planner (and torch); test_search checks that they agree
EXECUTORS = ("skills", "random", "aimed", "inverse")
SEARCHES = ("evidence", "scored", "reference")
DEFAULT_SEARCH = "scored"


class FiniteRange(click.FloatRange):
    """A float range that also refuses nan and inf (click's lets nan through)."""

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return v


def field_docs(cls) -> dict:
    """{field: its docstring} for a dataclass whose fields carry string literals below them."""
    import ast
    import inspect
    import textwrap

    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {a.target.id: " ".join(b.value.value.split()) for a, b in zip(body, body[1:])
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
            and isinstance(b.value.value, str)}


class FieldType(click.ParamType):
    """A dataclass field's type as a click type: int, finite float, optional float ('auto' for None),
    optional bool ('auto', 'on', 'off'), a tuple of ints ('256,256') or text (checked by the config)."""

    def __init__(self, kind):
        self.kind = kind
        self.name = {int: "integer", float: "float", float | None: "float|auto", bool | None: "auto|on|off",
                     tuple[int, ...]: "ints", str: "text"}[kind]

    def convert(self, value, param, ctx):
        if not isinstance(value, str) or self.kind is str:
            return value
        t = value.strip().lower()
        try:
            if self.kind is int:
                return int(t)
            if self.kind == (bool | None):
                return {"auto": None, "on": True, "true": True, "off": False, "false": False}[t]
            if self.kind == tuple[int, ...]:
                return util.parse_widths(t)
            v = None if self.kind == (float | None) and t in ("auto", "none") else float(t)
        except (ValueError, KeyError) as e:
            self.fail(str(e) if self.kind == tuple[int, ...] else f"{value!r} is not a valid {self.name}", param, ctx)
        if v is not None and not math.isfinite(v):
            self.fail(f"{value!r} must be finite", param, ctx)
        return v


def field_options(cls) -> list:
    """One click option per field of dataclass `cls`: its name, default and docstring."""
    import dataclasses
    import typing

    hints, docs, out = typing.get_type_hints(cls), field_docs(cls), []
    for fld in dataclasses.fields(cls):
        name, kind, opt = fld.name, hints[fld.name], "--" + fld.name.replace("_", "-")
        if kind is bool:
            out.append(click.Option([f"{opt}/--no-{opt[2:]}", name], default=fld.default, show_default=True,
                                    help=docs.get(name, "")))
        else:
            shown = ",".join(map(str, fld.default)) if isinstance(fld.default, tuple) else (
                "auto" if fld.default is None else True)
            out.append(click.Option([opt, name], type=FieldType(kind), default=fld.default, show_default=shown,
                                    help=docs.get(name, "")))
    return out


class ConfigCommand(click.Command):
    """A command with one option per field of some dataclasses, built when first needed (the
    classes' modules import torch, which `knot --help` and the other commands need not wait for)."""

    def __init__(self, *args, config_classes, **kwargs):
        super().__init__(*args, **kwargs)
        self._config_classes = config_classes

    def get_params(self, ctx):
        if self._config_classes is not None:
            classes, self._config_classes = self._config_classes(), None
            at = next(i for i, p in enumerate(self.params) if p.name == "quiet")
            self.params[at:at] = [opt for cls in classes for opt in field_options(cls)]
        return super().get_params(ctx)


def build_config(cls, values: dict):
    """An instance of dataclass `cls` from a command's parsed options (those named after its fields)."""
    import dataclasses

    return cls(**{f.name: values.pop(f.name) for f in dataclasses.fields(cls)})


def apply_recipe(rec, settings: dict, partition, level):
    """The recipe's values for every setting (and partition, level) not given on the command line."""
    import dataclasses

    ctx = click.get_current_context()
    given = lambda name: ctx.get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE  # noqa: E731
    for part in (rec.train, rec.sac):
        for f in dataclasses.fields(part):
            if not given(f.name):
                settings[f.name] = getattr(part, f.name)
    return (partition if given("partition") else rec.partition), (level if given("level") else rec.level)

