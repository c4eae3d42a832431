"""The CRLB planner reference (docs/methods.md §5) and the diagnostic reward modes (env.reward.mode)."""

from __future__ import annotations

import json
import math

import pytest
import torch

from uavtrack_rl.algorithms import FixedMovePolicy, PlannerPolicy, PursuitPolicy, SuggestedMovePolicy
from uavtrack_rl.config import ConfigError
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.training import RESULTS, Trainer
from uavtrack_rl.training.evaluation import evaluate, fixed_move_errors


def _env(num_envs=8, overrides=(), seed=0):
    return make_env(compose_config(["recipe=paper", *overrides]), num_envs=num_envs, seed=seed)  # the paper's env


# --- the planner ---------------------------------------------------------------------------------
def test_planner_picks_only_allowed_actions_and_full_power():
    env = _env(32)
    rollout = env.rollout(env.cfg.episode_slots, PlannerPolicy(env), break_when_any_done=False)
    action, mask = rollout["agents", "action"], rollout["agents", "action_mask"]
    assert mask.gather(-1, action.unsqueeze(-1)).all()
    assert action[..., 1:].max() < env.n_moves  # passive UAVs: moves only
    assert (action[..., 0] // env.n_moves == len(env.cfg.sensing.power_levels_w) - 1).all()  # p_max


def test_planner_honours_a_narrower_mask():
    env = _env(16)
    td = env.reset()
    mask = torch.zeros_like(td["agents", "action_mask"])
    allowed = torch.tensor([3, 17])  # two moves per UAV; the active UAV's at full power
    full = (len(env.cfg.sensing.power_levels_w) - 1) * env.n_moves
    mask[:, 1:, allowed] = True
    mask[:, 0, full + allowed] = True
    td["agents", "action_mask"] = mask
    action = PlannerPolicy(env)(td)["agents", "action"]
    assert mask.gather(-1, action.unsqueeze(-1)).all()
    assert torch.isin(action % env.n_moves, allowed).all()


def test_planner_is_deterministic_for_a_seed():
    env = _env(16)
    _, a = evaluate(PlannerPolicy(env), env, seed=3)
    _, b = evaluate(PlannerPolicy(env), env, seed=3)
    assert torch.equal(a["agents", "action"], b["agents", "action"])
    assert torch.equal(a["next", "error_m"], b["next", "error_m"])
    _, c = evaluate(PlannerPolicy(env), env, seed=4)
    assert not torch.equal(a["agents", "action"], c["agents", "action"])


def test_planner_predicts_the_geometry_the_env_flies():
    """Its candidate positions at the chosen moves are where ``env.step`` puts the UAVs (eq. 1)."""
    env = _env(16)
    policy = PlannerPolicy(env)
    td = env.reset()
    for _ in range(3):
        obs = td["agents", "observation"]
        cand, _ = policy.candidates(obs[..., :3] / env.cfg.obs.position_scale, torch.atan2(obs[..., 4], obs[..., 3]))
        td = policy(td)
        move = td["agents", "action"] % env.n_moves
        chosen = cand.gather(2, move.view(*move.shape, 1, 1).expand(*move.shape, 1, 3)).squeeze(2)
        td = env.step(td)["next"]
        # the observation round trip (x 1e-3 m^-1 and back) costs float32 rounding only
        torch.testing.assert_close(chosen, env._uav_pos, atol=1e-3, rtol=0)


def test_planner_step_is_the_exact_minimiser_of_its_cost():
    """The last UAV's move minimises CRLB + penalty x violations given the others' moves."""
    env = _env(32, ["env.constraints.l_min_m=300"])  # a tight l_min: the penalty term matters
    policy = PlannerPolicy(env)
    td = env.reset()
    for _ in range(5):
        td = env.step(policy(td))["next"]
    obs = td["agents", "observation"]
    cand, _ = policy.candidates(obs[..., :3] / env.cfg.obs.position_scale, torch.atan2(obs[..., 4], obs[..., 3]))
    choice = policy.plan(td)
    e, a, u, _ = cand.shape
    rows = torch.arange(e)
    plan = cand[rows.unsqueeze(-1), torch.arange(a), choice]  # (E, A, 3)
    geometry = plan.unsqueeze(1).expand(e, u, a, 3).clone()
    geometry[:, :, -1] = cand[:, -1]
    cost = policy.cost(geometry, td["estimate"])  # (E, U), the reference (non-incremental) form
    torch.testing.assert_close(cost[rows, choice[:, -1]], cost.min(-1).values)
    assert (cost.min(-1).values >= env.cfg.reward.violation_penalty).any()  # some scenarios pay penalties
    # return_costs: the same moves, and the last UAV's candidate costs are the reference form's
    same, costs = policy.plan(td, return_costs=True)
    assert torch.equal(same, choice) and costs.shape == (e, a, u)
    torch.testing.assert_close(costs[:, -1].to(cost.dtype), cost)
    assert torch.equal(costs.argmin(-1), choice)  # every UAV's pick is its cheapest at its turn


@pytest.mark.parametrize("noise", ["range_sum", "bistatic", "fixed_snr"])
def test_planner_turn_costs_are_the_reference_cost_at_every_turn(noise):
    """Every UAV's candidate costs at its turn equal :meth:`cost` (the non-incremental CRLB + penalty
    form) of the geometry at that turn: one sweep, so UAVs before it sit at their picks and UAVs
    after it at "hold course". Covers the active UAV's turn (every ray moves) and the passives'
    (the others' Fisher sum plus one term), all three noise models and a binding l_min."""
    env = _env(64, [f"env.noise.model={noise}", "env.constraints.l_min_m=300"])
    planner = PlannerPolicy(env, passes=1)
    td = env.reset()
    for _ in range(4):
        td = env.step(PursuitPolicy(env)(td))["next"]
    position, heading = planner.observed_pose(td["agents", "observation"])
    mask = td["agents", "action_mask"]
    choice, costs = planner.plan_moves(position, heading, td["estimate"], mask, return_costs=True)
    cand, cand_heading = planner.candidates(position, heading)
    allowed = planner.allowed_moves(mask)
    start = planner.hold_moves(heading, cand_heading, allowed)
    e, a, u, _ = cand.shape
    rows = torch.arange(e).unsqueeze(-1)
    for m in range(a):
        picks = torch.cat([choice[:, :m], start[:, m:]], 1)  # (E, A): the state at m's turn
        geometry = cand[rows, torch.arange(a), picks].unsqueeze(1).expand(e, u, a, 3).clone()
        geometry[:, :, m] = cand[:, m]
        reference = torch.where(allowed[:, m], planner.cost(geometry, td["estimate"]), math.inf)
        assert torch.equal(costs[:, m].isinf(), reference.isinf())
        torch.testing.assert_close(costs[:, m], reference, rtol=1e-6, atol=0)  # float64 sum reordered
        assert torch.equal(costs[:, m].argmin(-1), reference.argmin(-1))
    assert (costs[costs.isfinite()] >= env.cfg.reward.violation_penalty).any()  # the penalty term is exercised


def test_planner_beats_pursuit_on_crlb_and_oracle_is_no_worse():
    """s_curve, 32 fixed scenarios: pursuit's mean CRLB 21.8 m, the planner's 13.5 m, oracle 11.8 m."""
    env = _env(32, ["env=s_curve"])
    pursuit, _ = evaluate(PursuitPolicy(env), env, seed=0)
    planner, _ = evaluate(PlannerPolicy(env), env, seed=0)
    oracle, _ = evaluate(PlannerPolicy(env, oracle=True), env, seed=0)
    assert planner["crlb_m"] < 0.75 * pursuit["crlb_m"]
    assert oracle["crlb_m"] <= planner["crlb_m"]
    assert planner["error_m"] < pursuit["error_m"]


def test_planner_run_reports_every_reference(tmp_path):
    """``algo=planner`` evaluates the same policy as ``reference.planner``: identical metrics."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    Trainer(compose_config(["algo=planner", "preset=smoke"]), tmp_path).train()
    results = json.loads((tmp_path / RESULTS).read_text())
    assert set(results["reference"]) == {"random", "pursuit", "planner"}
    assert results["eval"] == results["reference"]["planner"]
    events = [p for p in (tmp_path / "tb").rglob("events.out.tfevents*")]
    tags = set().union(*(EventAccumulator(str(p)).Reload().Tags()["scalars"] for p in events))
    assert {"reference/planner/error_m", "reference/planner/crlb_m"} <= tags


def test_planner_config_errors():
    with pytest.raises(ConfigError, match="algo.passes"):
        from uavtrack_rl.config import to_structured, validate_train_config

        validate_train_config(to_structured(compose_config(["algo=planner", "algo.passes=0"])))


# --- the planner's suggestion in the observation (env.obs.planner_hint) ---------------------------
def test_planner_hint_is_the_planners_move_on_every_state():
    """The hint columns are a one-hot of ``PlannerPolicy``'s move on the same state, at reset and
    after steps flown by other policies; the columns before them are the plain observation's."""
    hinted, plain = _env(64, ["env.obs.planner_hint=move"], seed=5), _env(64, seed=5)
    assert hinted.obs_dim == plain.obs_dim + hinted.n_moves
    assert hinted.observation_spec["agents", "observation"].shape[-1] == hinted.obs_dim
    planner, pursuit = PlannerPolicy(hinted), PursuitPolicy(hinted)
    td, ref = hinted.reset(), plain.reset()
    for t in range(hinted.cfg.episode_slots):
        obs = td["agents", "observation"]
        hint = obs[..., plain.obs_dim:]
        assert torch.equal(hint.sum(-1), torch.ones_like(hint[..., 0]))  # exactly one suggestion per UAV
        assert torch.equal(hint.argmax(-1), planner.plan(td))
        assert torch.equal(obs[..., : plain.obs_dim], ref["agents", "observation"])
        action = (planner if t % 3 == 0 else pursuit)(td.clone())["agents", "action"]
        td = hinted.step(td.set(("agents", "action"), action))["next"]
        ref = plain.step(ref.set(("agents", "action"), action))["next"]
        assert torch.equal(td["error_m"], ref["error_m"])  # the hint changes no physics


def test_suggested_move_policy_flies_the_planner_action_for_action():
    env = _env(32, ["env.obs.planner_hint=move"], seed=2)
    _, a = evaluate(PlannerPolicy(env, passes=env.cfg.obs.planner_hint_passes), env, seed=3)
    _, b = evaluate(SuggestedMovePolicy(env), env, seed=3)
    assert torch.equal(a["agents", "action"], b["agents", "action"])
    with pytest.raises(ValueError, match="planner_hint=move"):
        SuggestedMovePolicy(_env(4))


@pytest.mark.parametrize("key,value", [("env.obs.planner_hint", "costs"), ("env.obs.planner_hint_passes", 0)])
def test_planner_hint_config_errors(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        _env(4, [f"{key}={value}"])


# --- the diagnostic reward modes ------------------------------------------------------------------
def _mean_distance(uavs, target):
    """Mean UAV-target distance written out in plain Python (m)."""
    return sum(math.dist(u, target) for u in uavs) / len(uavs)


@pytest.mark.parametrize("penalty", [0.0, 100.0])
def test_distance_reward_is_the_mean_uav_target_distance(penalty):
    env = _env(3, ["env.reward.mode=distance", f"env.reward.violation_penalty={penalty}",
                   "env.constraints.l_max_m=600"], seed=1)  # l_max 600 m: some slots violate
    rollout = env.rollout(4, break_when_any_done=False)
    nxt = rollout["next"]
    scale = env.cfg.obs.position_scale
    for i in range(3):
        for t in range(4):
            uavs = (nxt["agents", "observation"][i, t, :, :3].double() / scale).tolist()
            target = nxt["target_position"][i, t].double().tolist()
            expected = -_mean_distance(uavs, target) - penalty * nxt["violations"][i, t, 0].item()
            assert nxt["reward"][i, t, 0].item() == pytest.approx(expected, abs=1e-2)
    assert (nxt["violations"] > 0).any()


def test_distance_improvement_reward_is_the_one_slot_decrease():
    env = _env(3, ["env.reward.mode=distance_improvement", "env.reward.violation_penalty=0"], seed=2)
    rollout = env.rollout(4, break_when_any_done=False)
    scale = env.cfg.obs.position_scale

    def mean_distance(td, i):
        return _mean_distance((td["agents", "observation"][i, :, :3].double() / scale).tolist(),
                              td["target_position"][i].double().tolist())

    for i in range(3):
        for t in range(4):
            before, after = mean_distance(rollout[:, t], i), mean_distance(rollout["next"][:, t], i)
            assert rollout["next", "reward"][i, t, 0].item() == pytest.approx(before - after, abs=1e-2)


def test_default_reward_is_the_paper_reward_bit_for_bit():
    a = _env(64, seed=5)
    b = _env(64, ["env.reward.mode=paper"], seed=5)
    assert a.cfg.reward.mode == "paper"
    torch.manual_seed(0)
    ra = a.rollout(10, break_when_any_done=False)
    torch.manual_seed(0)
    rb = b.rollout(10, break_when_any_done=False)
    assert torch.equal(ra["next", "reward"], rb["next", "reward"])
    rw = a.cfg.reward
    expected = -ra["next", "error_m"].clamp_max(rw.error_clip_m) - rw.violation_penalty * ra["next", "violations"]
    assert torch.equal(ra["next", "reward"], expected)


def test_reward_mode_config_error():
    with pytest.raises(ConfigError, match="env.reward.mode"):
        _env(2, ["env.reward.mode=closeness"])


# --- the open-loop fixed-move family ---------------------------------------------------------------
def test_fixed_move_policy_flies_one_move_per_uav_the_active_one_at_full_power():
    env = _env(8)
    level = env.cfg.kinematics.pitch_grid_deg.index(0.0)  # pitch 0 in the middle of the grid
    straight = env.cfg.kinematics.yaw_grid_deg.index(0.0) * len(env.cfg.kinematics.pitch_grid_deg) + level
    rollout = env.rollout(env.cfg.episode_slots, FixedMovePolicy(env, 3, straight), break_when_any_done=False)
    action = rollout["agents", "action"]
    full = (len(env.cfg.sensing.power_levels_w) - 1) * env.n_moves
    assert (action[..., 0] == full + 3).all() and (action[..., 1:] == straight).all()
    # the passive UAVs fly straight and level: their altitude never changes, their heading neither
    obs = rollout["next", "agents", "observation"][..., 1:, :]
    start = rollout["agents", "observation"][:, :1, 1:, :]
    torch.testing.assert_close(obs[..., 2], start[..., 2].expand_as(obs[..., 2]))
    torch.testing.assert_close(obs[..., 3:5], start[..., 3:5].expand_as(obs[..., 3:5]))
    with pytest.raises(ValueError, match="passive_move"):
        FixedMovePolicy(env, 0, env.n_moves)


def test_fixed_move_errors_hold_every_pairs_evaluation():
    env = _env(4, ["env.kinematics.yaw_grid_deg=[-15,15]", "env.kinematics.pitch_grid_deg=[0]"])
    table = fixed_move_errors(env, seed=5)
    assert table.shape == (2, 2) and torch.isfinite(table).all()
    for active in range(2):
        for passive in range(2):
            assert table[active, passive].item() == evaluate(FixedMovePolicy(env, active, passive), env, 5)[0]["error_m"]
