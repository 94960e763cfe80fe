"""The recipes' flags: one per args-dataclass field, parsed back, ranges refused by name."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from formation_env.training.flags import add_arguments, check_ranges, field_docs, from_namespace


@dataclass(frozen=True)
class _Args:
    steps: int = 10
    """How many steps."""
    rate: float = 0.5
    """A learning rate."""
    sizes: tuple[int, ...] = (64, 64)
    """Layer sizes."""
    fast: bool = False
    """A switch."""
    target: float | None = None
    """Optional target."""


def _parse(argv: list[str], **kw) -> _Args:
    parser = argparse.ArgumentParser()
    add_arguments(parser, _Args, **kw)
    return from_namespace(parser.parse_args(argv), _Args)


def test_flags_round_trip_with_types_aliases_and_docs() -> None:
    args = _parse(
        ["--n", "3", "--rate", "0.1", "--sizes", "8", "4", "--fast", "yes", "--target", "none"],
        aliases={"steps": ("--n",)},
    )
    assert args == _Args(steps=3, rate=0.1, sizes=(8, 4), fast=True, target=None)
    assert _parse([]) == _Args()
    assert field_docs(_Args)["rate"] == "A learning rate."


def test_skipped_and_suppressed_flags() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, _Args, skip=frozenset({"rate"}), suppress_defaults=True)
    ns = parser.parse_args(["--steps", "2"])
    assert vars(ns) == {"steps": 2}  # not given: absent; skipped: no flag
    with pytest.raises(SystemExit):
        parser.parse_args(["--rate", "1"])


def test_a_bad_boolean_is_refused() -> None:
    with pytest.raises(SystemExit):
        _parse(["--fast", "maybe"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (_Args(steps=0), "--steps must be an integer >= 1, got 0"),
        (_Args(steps=True), "--steps must be an integer >= 1, got True"),
        (_Args(rate=0.0), "--rate must be a finite number > 0, got 0.0"),
        (_Args(rate=float("nan")), "--rate must be a finite number > 0, got nan"),
    ],
)
def test_ranges_are_refused_naming_flag_and_value(args: _Args, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        check_ranges(args, at_least_one=("steps",), positive=("rate",))
    check_ranges(_Args(), at_least_one=("steps",), positive=("rate",))  # the defaults pass


@dataclass
class _Base:
    gamma: float = 0.98
    """discount"""


@dataclass
class _Run(_Base):
    task: str = "ellipse5"
    """task name"""


def test_inherited_fields_keep_their_docs_and_follow_the_own_ones() -> None:
    assert field_docs(_Run) == {"gamma": "discount", "task": "task name"}
    parser = argparse.ArgumentParser()
    add_arguments(parser, _Run)
    flags = [a.option_strings[0] for a in parser._actions if a.option_strings[0] != "-h"]
    assert flags == ["--task", "--gamma"]
    assert from_namespace(parser.parse_args(["--gamma", "0.9"]), _Run) == _Run(gamma=0.9)


def test_both_recipes_share_one_definition_of_the_ppo_hyperparameters() -> None:
    import dataclasses

    from formation_env.training import ppo
    from formation_env.training.hyperparameters import PPOHyperparameters

    shared = {f.name: f.default for f in dataclasses.fields(PPOHyperparameters)}
    assert issubclass(ppo.Args, PPOHyperparameters)
    assert {k: getattr(ppo.Args(), k) for k in shared} == shared
