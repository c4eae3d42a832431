"""Export a trained run's per-UAV policies: ``python -m uavtrack_rl.export RUN_DIR [--out DIR]``.

Needs the optional extra ``export`` (``pip install -e ".[export]"``: ``onnx``, ``onnxruntime``).
Decentralised execution as the paper describes it: each UAV decides from its own observation with
its own network. For every UAV (``active``, ``passive_0`` .. ``passive_{M-1}``, as
:mod:`uavtrack_rl.envs.roles` names them, as the PettingZoo adapter does) this writes

- ``<uav>.onnx`` (opset 17, legacy TorchScript-based exporter): inputs ``observation`` float32
  ``(batch, obs_dim)`` and ``action_mask`` bool ``(batch, n)`` over the UAV's own actions (the
  active UAV's ``n_power * n_moves``, a passive UAV's ``n_moves``; True = allowed); outputs
  ``action`` (the index in the UAV's own action set), ``yaw_index``, ``pitch_index`` and, for the
  active UAV, ``power_index``, all int64 ``(batch,)``;
- ``<uav>.pt``: the same module as TorchScript (``torch.jit.load``), the same inputs and outputs;
- ``policy.json``: what the inputs and outputs mean (observation columns with their scales and
  units, the yaw / pitch / power grids, the action encoding, the decision rule).

The decision is the greedy action of the method's own acting head: ZD-RL the allowed action with the
largest quantile mean ``M(o, a)`` (docs/methods.md §1), VDN / QMIX / IDQN / QTRAN the allowed action
with the largest Q value (their per-UAV utilities), MAPPO / IPPO the mode of the masked categorical
distribution (docs/methods.md §2). A run without a trained network (the scripted references) is
refused with the reason. ``--check N`` then compares the ONNX and TorchScript decisions with the
torch policy's on ``N`` observations recorded from the policy's own greedy flights.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import warnings
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import Tensor, nn

RUN_DIR_KEY = "RUN_DIR"
DEFAULT_SUBDIR = "export"
SPEC_FILE = "policy.json"
OPSET = 17
_SCRIPTED = {"random": "draws uniform random actions", "pursuit": "flies a scripted pursuit law",
             "planner": "plans each move with the env's own CRLB model"}
_Q_METHODS = ("zdrl", "vdn", "qmix", "idqn", "qtran")
_PPO_METHODS = ("mappo", "ippo")
_DECISION = {
    "zdrl": "argmax over allowed actions of the quantile mean M(o, a) = mean_i Z(o, a, tau_i) (docs/methods.md §1)",
    "q": "argmax over allowed actions of the UAV's own Q value (utility) Q(o, a)",
    "ppo": "mode of the masked categorical distribution: argmax over allowed actions of softmax(logits)",
}


class ExportError(ValueError):
    """A run that cannot be exported; the message names the run and why, in one line."""


class UAVPolicy(nn.Module):
    """One UAV's greedy decision: ``(observation (B, obs_dim), action_mask (B, n)) -> action, yaw_index,
    pitch_index[, power_index]`` (int64 ``(B,)``).

    ``body`` maps the observation to the last hidden layer, ``head`` (``Linear``) to one score per own
    action; ``rule`` ``"argmax"`` takes the first maximal allowed score, ``"mode"`` the first maximal
    probability of ``softmax`` over the allowed logits (what ``MaskedCategorical.mode`` computes).
    """

    def __init__(self, body: nn.Module, head: nn.Linear, rule: str, n_moves: int, n_pitch: int, active: bool):
        super().__init__()
        self.body, self.head = body, head
        self.rule, self.n_moves, self.n_pitch, self.active = rule, n_moves, n_pitch, active

    def forward(self, observation: Tensor, action_mask: Tensor) -> tuple[Tensor, ...]:
        score = self.head(self.body(observation))
        if self.rule == "mode":
            logits = score.masked_fill(~action_mask, float("-inf"))
            score = torch.softmax(logits - logits.logsumexp(-1, keepdim=True), dim=-1)
        else:
            score = score.masked_fill(~action_mask, torch.finfo(score.dtype).min)
        action = score.argmax(-1)
        move = action % self.n_moves
        yaw, pitch = torch.div(move, self.n_pitch, rounding_mode="floor"), move % self.n_pitch
        if self.active:
            return action, yaw, pitch, torch.div(action, self.n_moves, rounding_mode="floor")
        return action, yaw, pitch


def _agent_net(mlp: nn.Module, agent: int, drop_last: bool) -> nn.Sequential:
    """Agent ``agent``'s network out of a TorchRL ``MultiAgentMLP`` with separate parameters per agent
    (the stacked ``params`` copied into plain ``Linear`` layers); without its last layer when ``drop_last``."""
    layers: list[nn.Module] = []
    for index, layer in enumerate(mlp._empty_net):
        if isinstance(layer, nn.Linear):
            params = mlp.params[str(index)]
            linear = nn.Linear(layer.in_features, layer.out_features)
            with torch.no_grad():
                linear.weight.copy_(params["weight"][agent])
                linear.bias.copy_(params["bias"][agent])
            layers.append(linear)
        elif next(layer.parameters(), None) is None and next(layer.buffers(), None) is None:
            layers.append(copy.deepcopy(layer))
        else:
            raise ExportError(f"layer {type(layer).__name__} of the per-UAV network holds parameters "
                              "this exporter does not copy")
    if drop_last:
        if not isinstance(layers[-1], nn.Linear):
            raise ExportError("the per-UAV network does not end with a Linear layer")
        layers = layers[:-1]
    return nn.Sequential(*layers)


def _head(weight: Tensor, bias: Tensor, columns: Tensor) -> nn.Linear:
    """A ``Linear`` with the rows ``columns`` of ``weight`` ``(U, H)`` and ``bias`` ``(U,)``."""
    linear = nn.Linear(weight.shape[1], len(columns))
    with torch.no_grad():
        linear.weight.copy_(weight.detach()[columns])
        linear.bias.copy_(bias.detach()[columns])
    return linear


def _find_greedy_net(policy: nn.Module) -> nn.Module:
    from uavtrack_rl.modules import MaskedGreedyHead

    for module in policy.modules():
        if isinstance(module, MaskedGreedyHead):
            return module.net
    raise ExportError("its greedy policy has no per-UAV linear head (MaskedGreedyHead) to export")


def _scripted_refusal(run_dir: str | Path, name: str) -> ExportError:
    why = _SCRIPTED.get(name, "trains no network")
    return ExportError(f"cannot export {RUN_DIR_KEY}={str(run_dir)!r}: algo={name} is a scripted reference that "
                       f"{why}; it has no trained network (exportable: {', '.join(_Q_METHODS + _PPO_METHODS)})")


def _refuse_scripted(run_dir: str | Path) -> None:
    """A scripted run writes ``results.json`` and no checkpoint: name it as what it is."""
    from uavtrack_rl.training.trainer import CHECKPOINT, RESULTS

    results = Path(run_dir) / RESULTS
    if not (Path(run_dir) / CHECKPOINT).exists() and results.exists():
        name = json.loads(results.read_text()).get("algo")
        if name in _SCRIPTED:
            raise _scripted_refusal(run_dir, name)


def load_run(run_dir: str | Path) -> tuple[Any, Any, Any]:
    """The run's config, its trained :class:`~uavtrack_rl.algorithms.Algorithm` (parameters loaded)
    and an env of one scenario built from the config; refuses a run without a trained network."""
    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.envs import make_env
    from uavtrack_rl.training.trainer import read_checkpoint

    _refuse_scripted(run_dir)
    state = read_checkpoint(run_dir, key=RUN_DIR_KEY)
    if "config" not in state:
        raise ExportError(f"cannot export {RUN_DIR_KEY}={str(run_dir)!r}: its checkpoint holds no config")
    cfg = to_structured(state["config"])
    name = cfg.algo.name
    if "loss" not in state:
        raise _scripted_refusal(run_dir, name)
    env = make_env(cfg, num_envs=cfg.num_envs, seed=cfg.seed)
    algo = build_algorithm(env, cfg.algo, cfg.train.total_frames)
    algo.loss.load_state_dict(state["loss"])
    return cfg, algo, make_env(cfg, num_envs=1, seed=cfg.seed)


def uav_policies(cfg: Any, algo: Any, env: Any) -> dict[str, UAVPolicy]:
    """One :class:`UAVPolicy` per UAV (``{"active": ..., "passive_0": ...}``), in eval mode."""
    from uavtrack_rl.envs.roles import agent_names

    name = cfg.algo.name
    mask = env.reset()["agents", "action_mask"][0]  # (A, U): each UAV's own actions, ascending
    n_pitch = len(cfg.env.kinematics.pitch_grid_deg)
    for m, row in enumerate(mask):  # a UAV's own action i is the env's action i: the allowed ones come first
        if not bool(row[: int(row.sum())].all()):
            raise ExportError(f"cannot export algo={name}: UAV {m}'s allowed actions are not the first "
                              f"{int(row.sum())} of the env's {row.numel()}, so its own action index is not the env's")
    out: dict[str, UAVPolicy] = {}
    if name in _Q_METHODS:
        net = _find_greedy_net(algo.policy)
        mlp = getattr(net, "mlp", net)  # ZD-RL's QuantileAgentNet holds the stacked MLP
        weight, bias = net.linear_head()  # ZD-RL: the quantile-averaged head, (A, U, H), (A, U)
        for m, agent in enumerate(agent_names(env.n_passive)):
            columns = mask[m].nonzero().squeeze(-1)
            out[agent] = UAVPolicy(_agent_net(mlp, m, drop_last=True), _head(weight[m], bias[m], columns),
                                   "argmax", env.n_moves, n_pitch, active=m == 0)
    elif name in _PPO_METHODS:
        mlp = algo.policy.module[0].module  # ProbabilisticActor: logits TensorDictModule first
        for m, agent in enumerate(agent_names(env.n_passive)):
            columns = mask[m].nonzero().squeeze(-1)
            full = _agent_net(mlp, m, drop_last=False)
            last = full[-1]
            out[agent] = UAVPolicy(full[:-1], _head(last.weight, last.bias, columns), "mode", env.n_moves,
                                   n_pitch, active=m == 0)
    else:
        raise ExportError(f"cannot export algo={name}: no exporter for this method "
                          f"(exportable: {', '.join(_Q_METHODS + _PPO_METHODS)})")
    for policy in out.values():
        policy.eval()
    return out


def _observation_columns(cfg: Any, n_agents: int, n_moves: int) -> list[dict[str, Any]]:
    o = cfg.env.obs
    pos, rng = o.position_scale, o.range_scale
    cols: list[dict[str, Any]] = [
        {"columns": [0, 3], "name": "position", "meaning": "the UAV's own position (x, y, z) times position_scale",
         "scale": pos, "unit": "m * scale"},
        {"columns": [3, 5], "name": "heading", "meaning": "cos and sin of the UAV's heading (yaw)", "unit": "1"},
        {"columns": [5, 6], "name": "range_sum", "meaning": "the UAV's measured range sum r_hat times range_scale "
         "(0 for the active UAV)", "scale": rng, "unit": "m * scale"},
    ]
    c = 6
    if o.include_estimate:
        cols.append({"columns": [c, c + 3], "name": "estimate_offset", "meaning": "the BS's last target estimate "
                     f"minus the UAV's position (world frame) times position_scale", "scale": pos, "unit": "m * scale"})
        c += 3
    if o.include_teammates:
        w = 3 * (n_agents - 1)
        cols.append({"columns": [c, c + w], "name": "teammate_offsets", "meaning": "the other UAVs' positions minus "
                     f"the UAV's, in UAV index order (world frame), times position_scale", "scale": pos,
                     "unit": "m * scale"})
        c += w
    if o.include_time:
        cols.append({"columns": [c, c + 1], "name": "time", "meaning": "slot / episode_slots", "unit": "1"})
        c += 1
    if o.planner_hint != "none":
        cols.append({"columns": [c, c + n_moves], "name": "planner_hint", "meaning": "one-hot of the move the BS's "
                     "CRLB planner suggests (computed at the BS, sent to the UAV)", "unit": "1"})
    return cols


def policy_spec(cfg: Any, env: Any, policies: dict[str, UAVPolicy]) -> dict[str, Any]:
    """The content of ``policy.json``."""
    kin, name = cfg.env.kinematics, cfg.algo.name
    rule = _DECISION["zdrl" if name == "zdrl" else "ppo" if name in _PPO_METHODS else "q"]
    agents = []
    for m, (agent, policy) in enumerate(policies.items()):
        n = policy.head.out_features
        outputs = {"action": f"int64 (batch,): index in this UAV's own {n} actions",
                   "yaw_index": "int64 (batch,): index into action.yaw_grid_deg",
                   "pitch_index": "int64 (batch,): index into action.pitch_grid_deg"}
        if policy.active:
            outputs["power_index"] = "int64 (batch,): index into action.power_levels_w"
        agents.append({"name": agent, "env_index": m, "role": "active" if policy.active else "passive",
                       "onnx": f"{agent}.onnx", "torchscript": f"{agent}.pt", "n_actions": n,
                       "inputs": {"observation": f"float32 (batch, {env.obs_dim})",
                                  "action_mask": f"bool (batch, {n}): True = allowed"},
                       "outputs": outputs})
    return {
        "format": "uavtrack-rl per-UAV policy export", "format_version": 1,
        "algo": name, "seed": cfg.seed, "trajectory": cfg.env.trajectory.name,
        "decision": rule, "onnx_opset": OPSET, "torch": torch.__version__,
        "obs_dim": env.obs_dim, "n_agents": env.n_agents, "agents": agents,
        "observation": {"dtype": "float32", "columns": _observation_columns(cfg, env.n_agents, env.n_moves)},
        "action": {
            "yaw_grid_deg": list(kin.yaw_grid_deg), "pitch_grid_deg": list(kin.pitch_grid_deg),
            "power_levels_w": list(cfg.env.sensing.power_levels_w), "n_moves": env.n_moves,
            "yaw_mode": kin.yaw_mode, "speed_mps": kin.speed_mps, "dt_s": kin.dt_s,
            "encoding": "move = yaw_index * len(pitch_grid_deg) + pitch_index; the active UAV's action = "
                        "power_index * n_moves + move, a passive UAV's action = move (the env's own "
                        "('agents', 'action') value for that UAV)",
            "slot_s": kin.dt_s,
        },
    }


def _example(env: Any, policy: UAVPolicy, batch: int = 2) -> tuple[Tensor, Tensor]:
    return (torch.zeros(batch, env.obs_dim), torch.ones(batch, policy.head.out_features, dtype=torch.bool))


def export_run(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the ONNX, TorchScript and ``policy.json`` files of ``run_dir`` into ``out`` (default
    ``RUN_DIR/export``); returns ``out``."""
    cfg, algo, env = load_run(run_dir)
    policies = uav_policies(cfg, algo, env)
    out = Path(run_dir) / DEFAULT_SUBDIR if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for agent, policy in policies.items():
        example = _example(env, policy)
        names = ["action", "yaw_index", "pitch_index"] + (["power_index"] if policy.active else [])
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # the legacy exporter's and TorchScript's deprecation notices
            torch.onnx.export(policy, example, str(out / f"{agent}.onnx"), dynamo=False, opset_version=OPSET,
                              input_names=["observation", "action_mask"], output_names=names,
                              dynamic_axes={k: {0: "batch"} for k in ["observation", "action_mask", *names]})
            traced = torch.jit.trace(policy, example)
            traced.save(str(out / f"{agent}.pt"))
    (out / SPEC_FILE).write_text(json.dumps(policy_spec(cfg, env, policies), indent=2))
    return out


# ------------------------------------------------------------------ running the exported models
class OnnxTeamPolicy:
    """The exported models flying the team in a :class:`~uavtrack_rl.envs.UAVTrackingEnv`: one
    onnxruntime ``InferenceSession`` per UAV, each fed its own observation row and mask columns.

    Called on the env's tensordict, it writes ``("agents", "action")`` ``(E, A)`` (a passive UAV's
    own action is its move, the env's own value for it).
    """

    def __init__(self, models_dir: str | Path, env: Any, threads: int = 1):
        import onnxruntime as ort

        models_dir = Path(models_dir)
        spec_path = models_dir / SPEC_FILE
        if not spec_path.exists():
            raise FileNotFoundError(f"invalid value --models={str(models_dir)!r}: no {SPEC_FILE} there "
                                    f"(write it with python -m uavtrack_rl.export RUN_DIR --out DIR)")
        self.spec = json.loads(spec_path.read_text())
        if self.spec["obs_dim"] != env.obs_dim or self.spec["n_agents"] != env.n_agents:
            raise ValueError(f"invalid value --models={str(models_dir)!r}: exported for obs_dim="
                             f"{self.spec['obs_dim']}, {self.spec['n_agents']} UAVs; the env has obs_dim="
                             f"{env.obs_dim}, {env.n_agents} UAVs")
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
        self.ort_sessions = [ort.InferenceSession(str(models_dir / a["onnx"]), options,
                                              providers=["CPUExecutionProvider"]) for a in self.spec["agents"]]
        self.n_actions = [a["n_actions"] for a in self.spec["agents"]]

    def actions(self, observation: Tensor, mask: Tensor) -> Tensor:
        """``(N, A, obs_dim)`` and the env's padded mask ``(N, A, U)`` -> ``(N, A)`` int64 actions."""
        obs, msk = observation.detach().cpu().float().numpy(), mask.detach().cpu().numpy()
        cols = []
        for m, (ort_session, n) in enumerate(zip(self.ort_sessions, self.n_actions)):
            action, = ort_session.run(["action"], {"observation": obs[:, m], "action_mask": msk[:, m, :n]})
            cols.append(torch.from_numpy(action))
        return torch.stack(cols, dim=-1).to(observation.device)

    def __call__(self, td):
        obs, mask = td.get(("agents", "observation")), td.get(("agents", "action_mask"))
        shape = obs.shape[:-1]
        action = self.actions(obs.reshape(-1, *obs.shape[-2:]), mask.expand(*shape, mask.shape[-1])
                              .reshape(-1, *mask.shape[-2:]))
        td.set(("agents", "action"), action.reshape(shape))
        return td


def recorded_observations(cfg: Any, policy: Any, n: int) -> tuple[Tensor, Tensor]:
    """``n`` team observations ``(n, A, obs_dim)`` and masks ``(n, A, U)`` from greedy flights of
    ``policy`` on ``ceil(n / V)`` fresh scenarios of ``cfg`` (seeded with ``train.eval_seed + 1``)."""
    from uavtrack_rl.envs import make_env
    from uavtrack_rl.training.evaluation import evaluate

    v = cfg.env.episode_slots
    env = make_env(cfg, num_envs=-(-n // v), seed=cfg.train.eval_seed + 1)
    _, rollout = evaluate(policy, env, cfg.train.eval_seed + 1)
    obs = rollout.get(("agents", "observation"))
    mask = rollout.get(("agents", "action_mask"))
    return obs.reshape(-1, *obs.shape[-2:])[:n], mask.expand(*obs.shape[:-1], mask.shape[-1]).reshape(
        -1, *mask.shape[-2:])[:n]


def torch_actions(policy: Any, observation: Tensor, mask: Tensor) -> Tensor:
    """The run's own torch greedy policy on ``(N, A, obs_dim)`` observations: ``(N, A)`` actions."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    n, a = observation.shape[:2]
    td = TensorDict({"agents": TensorDict({"observation": observation, "action_mask": mask}, [n, a])}, [n])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return policy(td).get(("agents", "action")).clone()


def check_agreement(run_dir: str | Path, models_dir: str | Path, n: int = 10_000) -> dict[str, Any]:
    """How often the ONNX and TorchScript decisions equal the torch policy's, per UAV, on ``n``
    observations recorded from the torch policy's greedy flights."""
    cfg, algo, env = load_run(run_dir)
    obs, mask = recorded_observations(cfg, algo.policy, n)
    reference = torch_actions(algo.policy, obs, mask)
    onnx = OnnxTeamPolicy(models_dir, env).actions(obs, mask)
    spec = json.loads((Path(models_dir) / SPEC_FILE).read_text())
    script = []
    with torch.no_grad():
        for m, agent in enumerate(spec["agents"]):
            module = torch.jit.load(str(Path(models_dir) / agent["torchscript"]))
            script.append(module(obs[:, m], mask[:, m, : agent["n_actions"]])[0])
    script = torch.stack(script, -1)
    names = [a["name"] for a in spec["agents"]]
    return {"observations": int(obs.shape[0]),
            "onnx_equal": {a: int((onnx[:, m] == reference[:, m]).sum()) for m, a in enumerate(names)},
            "torchscript_equal": {a: int((script[:, m] == reference[:, m]).sum()) for m, a in enumerate(names)}}


def onnx_policy_factory(run_dir: str | Path, models_dir: str | Path | None = None) -> tuple[Any, Any]:
    """The run's config and a ``policy_for(env)`` flying its exported ONNX models (default
    ``RUN_DIR/export``), as :func:`uavtrack_rl.evaluate.load_policy_factory` gives the torch policy."""
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.training.trainer import read_checkpoint

    state = read_checkpoint(run_dir, key=RUN_DIR_KEY)
    if "config" not in state:
        raise ValueError(f"invalid value {RUN_DIR_KEY}={str(run_dir)!r}: its checkpoint holds no config")
    models_dir = Path(run_dir) / DEFAULT_SUBDIR if models_dir is None else Path(models_dir)
    return to_structured(state["config"]), lambda env: OnnxTeamPolicy(models_dir, env)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m uavtrack_rl.export",
                                     description="Export a trained run's per-UAV greedy policies (ONNX, TorchScript).")
    parser.add_argument("run_dir", metavar=RUN_DIR_KEY, help="a run directory holding checkpoint.pt")
    parser.add_argument("--out", type=Path, default=None, help=f"output directory (default RUN_DIR/{DEFAULT_SUBDIR})")
    parser.add_argument("--check", type=int, default=0, metavar="N",
                        help="compare the exported decisions with the torch policy's on N recorded observations")
    args = parser.parse_args(argv)
    try:
        out = export_run(args.run_dir, args.out)
        report = check_agreement(args.run_dir, out, args.check) if args.check else None
    except (ExportError, ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    spec = json.loads((out / SPEC_FILE).read_text())
    print(f"{spec['algo']} (seed {spec['seed']}) from {args.run_dir}: {len(spec['agents'])} UAV policies in {out}")
    for agent in spec["agents"]:
        size = (out / agent["onnx"]).stat().st_size / 1024
        print(f"  {agent['name']:10s} {agent['onnx']} ({size:.1f} KB), {agent['torchscript']}: "
              f"obs {spec['obs_dim']}, {agent['n_actions']} actions")
    if report:
        n = report["observations"]
        for kind in ("onnx_equal", "torchscript_equal"):
            equal = ", ".join(f"{a} {k}/{n}" for a, k in report[kind].items())
            print(f"  {kind.split('_')[0]} = torch policy: {equal}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
