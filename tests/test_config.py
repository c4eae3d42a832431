"""The composed configuration: the default is the paper's setting, a preset is the budget."""

from __future__ import annotations

import itertools

import pytest
from omegaconf import OmegaConf

from uavtrack_rl import CONF_DIR
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config

#: The keys that make a budget: a preset sets them, a recipe never does.
BUDGET_KEYS = ("num_envs", "train.total_frames", "train.frames_per_batch", "train.updates_per_batch",
               "train.batch_size", "train.buffer_size", "train.eval_every_batches", "train.eval_episodes")
PRESETS = sorted(p.stem for p in (CONF_DIR / "preset").glob("*.yaml"))
RECIPES = sorted(p.stem for p in (CONF_DIR / "recipe").glob("*.yaml"))


def test_the_config_groups_are_found():
    assert {"ci_learn", "paper", "quick", "smoke"} <= set(PRESETS)
    assert {"paper", "planner_hint"} <= set(RECIPES)


@pytest.mark.parametrize("preset,recipe", list(itertools.product(PRESETS, RECIPES)))
def test_every_preset_recipe_pair_composes_the_presets_budget(preset, recipe):
    own = OmegaConf.load(CONF_DIR / "preset" / f"{preset}.yaml")
    cfg = compose_config([f"preset={preset}", f"recipe={recipe}"])
    for key in BUDGET_KEYS:
        assert OmegaConf.select(own, key) is not None, f"preset {preset} does not set {key}"
        assert OmegaConf.select(cfg, key) == OmegaConf.select(own, key), (preset, recipe, key)


@pytest.mark.parametrize("recipe", RECIPES)
def test_no_recipe_sets_a_budget_key(recipe):
    own = OmegaConf.load(CONF_DIR / "recipe" / f"{recipe}.yaml")
    assert [key for key in BUDGET_KEYS if OmegaConf.select(own, key) is not None] == []


def test_the_default_is_the_papers_setting():
    """No planner in the observation or the env step, no teacher, the paper's reward."""
    cfg = to_structured(compose_config([]))
    assert cfg.algo.name == "zdrl"
    assert cfg.env.obs.planner_hint == "none"
    assert cfg.algo.teacher == "none"
    assert cfg.env.reward.mode == "paper"
    assert (cfg.env.obs.include_estimate, cfg.env.obs.include_teammates, cfg.env.obs.include_time) == (False,) * 3
    # the default recipe is paper: composing it explicitly changes nothing
    assert cfg == to_structured(compose_config(["recipe=paper"]))
    hint = to_structured(compose_config(["recipe=planner_hint"]))
    assert (hint.env.obs.planner_hint, hint.algo.teacher) == ("move", "planner")


def test_the_paper_preset_gives_200064_iterations():
    for recipe in RECIPES:
        t = to_structured(compose_config(["preset=paper", f"recipe={recipe}"])).train
        assert t.total_frames % t.frames_per_batch == 0
        assert t.total_frames // t.frames_per_batch * t.updates_per_batch == 200_064
