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


def test_the_paper_preset_gives_200064_iterations_one_new_transition_each():
    for recipe in RECIPES:
        t = to_structured(compose_config(["preset=paper", f"recipe={recipe}"])).train
        assert t.total_frames % t.frames_per_batch == 0
        # updates start with the first batch after which the buffer holds one sampled batch
        first = -(-max(t.batch_size, t.init_random_frames) // t.frames_per_batch)
        assert (t.total_frames // t.frames_per_batch - first + 1) * t.updates_per_batch == 200_064
        # the paper's single-env data regime: one new joint transition per gradient step, so a
        # transition stays in Table III's 2,000-transition buffer for 2,000 updates
        assert t.updates_per_batch == t.frames_per_batch and t.buffer_size == 2000 and t.batch_size == 512


# --- each method's own schema --------------------------------------------------------------------

def test_the_registry_the_schemas_and_the_algo_group_name_the_same_methods():
    from uavtrack_rl.algorithms import ALGORITHMS
    from uavtrack_rl.algorithms.configs import METHOD_CONFIGS

    assert list(ALGORITHMS) == list(METHOD_CONFIGS)
    assert set(METHOD_CONFIGS) == {p.stem for p in (CONF_DIR / "algo").glob("*.yaml")}
    assert {name: entry.config for name, entry in ALGORITHMS.items()} == METHOD_CONFIGS
    # the replay learners are the off-policy loop's, MAPPO/IPPO the on-policy loop's
    assert [name for name, entry in ALGORITHMS.items() if entry.off_policy] == ["zdrl", "vdn", "qmix", "idqn", "qtran"]


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml")))
def test_each_method_composes_into_its_own_class_with_its_yaml_values(name):
    from uavtrack_rl.algorithms.configs import METHOD_CONFIGS, method_keys

    algo = to_structured(compose_config([f"algo={name}"])).algo
    assert type(algo) is METHOD_CONFIGS[name] and algo.name == name
    own = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "algo" / f"{name}.yaml"))
    assert set(own) <= set(method_keys(name)), f"conf/algo/{name}.yaml sets a key its method lacks"
    assert {key: getattr(algo, key) for key in own} == own
    # only the keys that may be null are (the node Hydra composes holds None for unset keys)
    assert [key for key in method_keys(name) if getattr(algo, key) is None] in ([], ["soft_update_tau"])


@pytest.mark.parametrize("name, key, value, owner", [
    ("vdn", "n_quantiles", "4", "algo=zdrl"),
    ("zdrl", "centralized_critic", "true", "algo=mappo, algo=ippo"),
    ("mappo", "n_steps", "3", "the off-policy methods (zdrl, vdn, qmix, idqn, qtran)"),
    ("pursuit", "lr", "0.1", "the trained methods"),
    ("qmix", "clip_epsilon", "0.1", "algo=mappo, algo=ippo"),
])
def test_a_key_the_method_does_not_use_is_refused_naming_key_and_method(name, key, value, owner):
    from uavtrack_rl.config import ConfigError

    with pytest.raises(ConfigError) as err:
        to_structured(compose_config([f"algo={name}", f"algo.{key}={value}"]))
    assert err.value.key == f"algo.{key}"
    assert f"not a key of algo={name} (a key of {owner}" in str(err.value)
    assert len(str(err.value).splitlines()) == 1


def test_a_dict_or_a_dataclass_is_checked_against_the_chosen_method_too():
    from uavtrack_rl.algorithms.configs import VDNConfig, ZDRLConfig
    from uavtrack_rl.config import ConfigError, RootConfig

    with pytest.raises(ConfigError, match=r"algo\.n_quantiles=4: not a key of algo=vdn"):
        to_structured({"algo": {"name": "vdn", "n_quantiles": 4}})
    cfg = to_structured({"algo": {"name": "vdn", "gamma": 0.5}})
    assert type(cfg.algo) is VDNConfig and cfg.algo.gamma == 0.5
    # a RootConfig holding another method's class is rebuilt as the named method's (or refused)
    assert type(to_structured(RootConfig(algo=VDNConfig())).algo) is VDNConfig
    with pytest.raises(ConfigError, match=r"algo\.n_quantiles=8: not a key of algo=vdn"):
        to_structured(RootConfig(algo=ZDRLConfig(name="vdn")))


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml")))
def test_the_opt_in_recipe_composes_for_every_method(name):
    """``recipe=planner_hint`` sets the teacher for every method: a key of every schema."""
    cfg = to_structured(compose_config([f"algo={name}", "recipe=planner_hint"]))
    assert (cfg.algo.teacher, cfg.env.obs.planner_hint) == ("planner", "move")


# --- a bad value on the command line: one line, no traceback ------------------------------------

ENTRY_POINTS = {"train.py": [str(CONF_DIR.parent / "train.py")], "-m": ["-m", "uavtrack_rl.train"]}


BAD_VALUES = [  # overrides, the key the line names, what else it shows
    (["algo=vdn", "algo.n_quantiles=4"], "algo.n_quantiles", "algo=vdn"),
    (["algo.lr=-1"], "algo.lr", "must be > 0"),
    (["algo=zdrl", "algo.centralized_critic=true"], "algo.centralized_critic", "algo=zdrl"),
    (["algo.lrr=0.1"], "algo.lrr", "algo=zdrl has ["),
    (["algo=dqn"], "algo", "must be one of ["),
    (["env.trajectory.speed_mps=abc"], "env.trajectory.speed_mps", "could not be converted"),
]


# train.py is the module's main(): the two cases of the README for it, every case for the module
@pytest.mark.parametrize("entry, overrides, key, shown", [
    ("-m", *case) for case in BAD_VALUES] + [("train.py", *case) for case in BAD_VALUES[:2]])
def test_a_bad_value_ends_the_command_with_one_line(entry, overrides, key, shown, tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, *ENTRY_POINTS[entry], *overrides, "preset=smoke",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode != 0
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: invalid config value {key}=") and shown in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not (tmp_path / "run" / "results.json").exists()
