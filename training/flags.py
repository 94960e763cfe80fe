"""Command-line flags from a recipe's args dataclass: one flag per field.

Why here: a training recipe owns its flags. Its ``Args`` dataclass (types, defaults, one
docstring per field) is the single description of a run, and this module turns it into
argparse flags, so that ``formation-env train`` and any other front end show the same
names, defaults and help. argparse rather than tyro: the documented commands use
``--flag true/false``, ``--net-arch 64 64`` and aliases such as ``--timesteps``, which
tyro spells differently, and tyro builds its own parser rather than a subparser.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import typing
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["field_docs", "add_arguments", "from_namespace", "flag_name", "check_ranges"]


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each dataclass field (for ``--help``), read from the source of
    ``cls`` and of the dataclasses it inherits from (a subclass's own text wins)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        tree = ast.parse(inspect.getsource(klass))
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = nxt.value.value.strip()
    return docs


def _fields_own_first(cls: type) -> list[dataclasses.Field[Any]]:
    """The fields of ``cls``, its own first and then the inherited ones (``dataclasses``
    puts a base class's fields first; ``--help`` should start with the run's own)."""
    own = set(cls.__dict__.get("__annotations__", {}))
    fields = dataclasses.fields(cls)
    return [f for f in fields if f.name in own] + [f for f in fields if f.name not in own]


def _bool(text: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _optional(conv: Any) -> Any:
    def parse(text: str) -> Any:
        return None if text.strip().lower() in ("none", "") else conv(text)

    parse.__name__ = getattr(conv, "__name__", "value")
    return parse


def add_arguments(
    parser: Any,
    cls: type,
    aliases: Mapping[str, Sequence[str]] | None = None,
    *,
    skip: frozenset[str] = frozenset(),
    suppress_defaults: bool = False,
) -> None:
    """Add one ``--field-name`` flag per field of the dataclass ``cls`` to ``parser``.

    Args:
        parser: the parser, subparser or argument group to extend.
        cls: the args dataclass; ``bool`` fields take ``true/false``, ``tuple`` fields
            one or more integers, ``X | None`` fields also ``none``.
        aliases: field name -> extra flag spellings (e.g. ``--timesteps``).
        skip: fields that get no flag (already added by another recipe's dataclass).
        suppress_defaults: leave flags that are not given out of the namespace, so that
            a front end with two recipes can tell which of a recipe's flags were given.
    """
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    aliases = aliases or {}
    for f in _fields_own_first(cls):
        if f.name in skip:
            continue
        hint = hints[f.name]
        names = ["--" + f.name.replace("_", "-"), *aliases.get(f.name, ())]
        default = argparse.SUPPRESS if suppress_defaults else f.default
        help_text = f"{docs.get(f.name, '')} (default: {f.default})"
        origin = typing.get_origin(hint)
        args_ = typing.get_args(hint)
        if hint is bool:
            parser.add_argument(
                *names, dest=f.name, type=_bool, default=default, metavar="BOOL", help=help_text
            )
        elif origin is tuple:
            parser.add_argument(
                *names, dest=f.name, type=int, nargs="+", default=default, help=help_text
            )
        else:
            base = next((a for a in args_ if a is not type(None)), hint) if args_ else hint
            conv = _optional(base) if type(None) in args_ else base
            parser.add_argument(*names, dest=f.name, type=conv, default=default, help=help_text)


def from_namespace(ns: argparse.Namespace, cls: type) -> Any:
    """Build ``cls`` from parsed flags (lists of ``tuple`` fields become tuples)."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not hasattr(ns, f.name):
            continue
        value = getattr(ns, f.name)
        if typing.get_origin(hints[f.name]) is tuple and isinstance(value, list):
            value = tuple(value)
        values[f.name] = value
    return cls(**values)


def flag_name(field: str) -> str:
    """The command-line spelling of a field: ``total_timesteps`` -> ``--total-timesteps``."""
    return "--" + field.replace("_", "-")


def check_ranges(
    args: Any,
    *,
    at_least_one: Sequence[str] = (),
    at_least_zero: Sequence[str] = (),
    positive: Sequence[str] = (),
    non_negative: Sequence[str] = (),
) -> None:
    """Refuse a recipe's fields outside their ranges, naming the flag and the value.

    Args:
        args: the args dataclass instance.
        at_least_one, at_least_zero: integer fields (bools refused) with that lower bound.
        positive, non_negative: finite number fields, ``> 0`` or ``>= 0``.

    Raises:
        ValueError: the first field out of its range.
    """
    for name in (*at_least_one, *at_least_zero):
        v = getattr(args, name)
        low = 1 if name in at_least_one else 0
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{flag_name(name)} must be an integer >= {low}, got {v!r}")
    for name in (*positive, *non_negative):
        v = getattr(args, name)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not (ok and (v > 0 if name in positive else v >= 0)):
            bound = "> 0" if name in positive else ">= 0"
            raise ValueError(f"{flag_name(name)} must be a finite number {bound}, got {v!r}")
