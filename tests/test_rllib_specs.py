"""``rllib:PATH`` policy specs: parsed, labelled and checked like ``ppo:PATH`` (no Ray needed)."""

from __future__ import annotations

import pytest

from formation_env.baselines.specs import (
    load_policy_spec,
    policy_factory,
    policy_label,
    split_policy_specs,
)


def test_rllib_specs_split_label_and_factory():
    assert split_policy_specs(["rllib:runs/a,b/final,robust"]) == ["rllib:runs/a,b/final", "robust"]
    assert policy_label("rllib:runs/ellipse5_v1__rllib__s0/final/") == (
        "rllib:ellipse5_v1__rllib__s0/final"
    )
    assert callable(policy_factory("rllib:runs/x/final"))


def test_rllib_spec_without_a_path_is_refused():
    with pytest.raises(ValueError, match="needs a checkpoint folder"):
        load_policy_spec("rllib:", env=None)


def test_unknown_spec_lists_rllib():
    with pytest.raises(ValueError, match="rllib:PATH"):
        policy_factory("nope")
