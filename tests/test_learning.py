"""Learning improves on random with a CI-sized, seeded budget (``preset=ci_learn``, s_curve).

The bar: ZD-RL, VDN, QTRAN and MAPPO as the paper trains them (``recipe=paper``) each
cut the mean evaluation error by at least 20 % relative to the random policy on the same evaluation
scenarios. Pursuit's figure is printed beside them. With the opt-in recipe beyond the paper
(``recipe=planner_hint``) and 32 updates per batch, ZD-RL beats pursuit on the CI scenario.
"""

from __future__ import annotations

import pytest

from uavtrack_rl.envs import compose_config
from uavtrack_rl.training import Trainer


@pytest.mark.slow
@pytest.mark.parametrize("method", ["zdrl", "vdn", "qtran", "mappo"])
def test_learning_beats_random_by_20_percent(method, tmp_path):
    results = Trainer(compose_config([f"algo={method}", "preset=ci_learn", "recipe=paper"]), tmp_path).train()
    random_err = results["reference"]["random"]["error_m"]
    pursuit_err = results["reference"]["pursuit"]["error_m"]
    learned = results["eval"]["error_m"]
    print(f"{method}: learned {learned:.1f} m (median {results['eval']['error_median_m']:.1f} m), "
          f"random {random_err:.1f} m, pursuit {pursuit_err:.1f} m, {results['iterations']} iterations")
    assert learned <= 0.8 * random_err


@pytest.mark.slow
def test_default_learner_closes_80_percent_of_pursuits_gain_on_a_distance_reward(tmp_path):
    """Sanity: with a reward whose optimum is known, the default learner (ZD-RL, its
    defaults: gamma 0.9, N = 8, lr 5e-4; ``recipe=paper``, the default, pinned: ``recipe=planner_hint``'s
    teacher and hint aim at the paper's objective, the CRLB, not at this reward) learns to close in on the target. The diagnostic reward
    ``env.reward.mode=distance_improvement`` pays the slot's decrease of the UAVs' mean distance to the
    true target (no penalty), so an episode's reward sum is the distance closed; the UAVs see the
    BS's estimate (``env.obs.include_estimate``: without it no policy knows where the target is).
    Bar: at least 80 % of pursuit's gain over random in reward sum. The budget is the CI scenario's
    with 40x the gradient steps (6,400): with ci_learn's own 160 the same learner closes 17 %,
    with 1,600 43 % (the plateau at the quick budget is a shortage of gradient steps)."""
    cfg = compose_config(["algo=zdrl", "preset=ci_learn", "recipe=paper", "env.reward.mode=distance_improvement",
                          "env.reward.violation_penalty=0", "env.obs.include_estimate=true",
                          "train.updates_per_batch=160"])
    results = Trainer(cfg, tmp_path).train()
    ref = results["reference"]
    random_sum, pursuit_sum = ref["random"]["reward_sum"], ref["pursuit"]["reward_sum"]
    learned = results["eval"]["reward_sum"]
    fraction = (learned - random_sum) / (pursuit_sum - random_sum)
    print(f"distance closed per episode: learned {learned:.1f} m, random {random_sum:.1f} m, pursuit "
          f"{pursuit_sum:.1f} m, planner {ref['planner']['reward_sum']:.1f} m: {100 * fraction:.0f} % of pursuit's gain")
    assert pursuit_sum > random_sum
    assert fraction >= 0.8


@pytest.mark.slow
def test_zdrl_with_the_planner_hint_recipe_beats_pursuit_on_the_ci_scenario(tmp_path):
    """``recipe=planner_hint`` (the BS's suggested move in the observation, the planner teacher)
    with 32 updates per batch (``train.updates_per_batch=32``, as its measured table) on the CI
    budget, judged on 1,024 evaluation scenarios, held to the main job's bar of 0.9 x pursuit. Measured: 30.7 m against
    pursuit's 37.3 (0.82 x), the planner's 32.1 and random's 72.5 (56 s on a quiet 2-core machine)."""
    cfg = compose_config(["algo=zdrl", "preset=ci_learn", "recipe=planner_hint", "train.updates_per_batch=32",
                          "train.eval_episodes=1024"])
    results = Trainer(cfg, tmp_path).train()
    ref = results["reference"]
    learned = results["eval"]["error_m"]
    print(f"zdrl, recipe=planner_hint: {learned:.1f} m, pursuit {ref['pursuit']['error_m']:.1f} m, planner "
          f"{ref['planner']['error_m']:.1f} m, random {ref['random']['error_m']:.1f} m")
    assert learned < ref["pursuit"]["error_m"]
    assert learned <= 0.9 * ref["pursuit"]["error_m"]
