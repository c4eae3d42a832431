"""Issue 8 diagnostic: can per-agent Q nets (a VDN sum) learn the one-slot CRLB improvement by regression?

Run: ``python benchmarks/crlb_regression_diagnostic.py STEPS OBS TARGET`` with ``OBS`` 1 (estimate and
teammates in the observation) or 0, and ``TARGET`` ``log`` (100 x the one-slot decrease of
ln crlb_full_power_m) or ``raw`` (the decrease of crlb_m in metres). Collects 256 x 400 random-flight
transitions, fits per-agent MLPs (2 x 64, Adam 5e-4, batch 512) by least squares, then evaluates the
greedy one-step policy (active UAV at full power) beside random and pursuit on the 128 quick-preset
evaluation scenarios. Prints the target's quantiles, the loss and the three policies' metrics.
"""
import sys, time, torch
torch.set_num_threads(1)
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.config import to_structured
from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.training.evaluation import evaluate
from torchrl.modules import MultiAgentMLP
from torch import nn
steps = int(sys.argv[1]); obsx = sys.argv[2] == "1"
ov = ["env.obs.include_estimate=true", "env.obs.include_teammates=true"] if obsx else []
cfg = to_structured(compose_config(["recipe=paper", "algo=vdn"] + ov))
env = make_env(cfg, num_envs=256, seed=0)
rand = build_algorithm(env, to_structured(compose_config(["algo=random"])).algo, 1).policy
with torch.no_grad():
    data = env.rollout(400, rand, break_when_any_done=False, auto_reset=True)  # (256, 400) with resets
data = data.reshape(-1)
nd = ~data["next","done"].squeeze(-1)
obs, act, mask = data["agents","observation"], data["agents","action"], data["agents","action_mask"]
r = (data["crlb_full_power_m"].log() - data["next","crlb_full_power_m"].log()).squeeze(-1) * 100 if sys.argv[3] == "log" else (data["crlb_m"] - data["next","crlb_m"]).squeeze(-1)
q = torch.quantile(r, torch.tensor([0.01, 0.1, 0.5, 0.9, 0.99])); print("quantiles", q.tolist())
print("transitions", len(r), "r std", r.std().item(), "mean", r.mean().item())
net = MultiAgentMLP(env.obs_dim, env.n_actions, env.n_agents, centralized=False, share_params=False, depth=2, num_cells=64, activation_class=nn.ReLU)
opt = torch.optim.Adam(net.parameters(), lr=5e-4)
t0 = time.time()
for i in range(steps):
    idx = torch.randint(len(r), (512,))
    q = net(obs[idx]).gather(-1, act[idx].unsqueeze(-1)).squeeze(-1).sum(-1)
    loss = (q - r[idx]).pow(2).mean()
    opt.zero_grad(); loss.backward(); opt.step()
    if i % max(1, steps // 5) == 0: print(i, loss.item(), flush=True)
print("train s", time.time() - t0)
class Greedy:
    def __call__(self, td):
        q = net(td["agents","observation"]).masked_fill(~td["agents","action_mask"], -1e9)
        q[:, 0, :75] = -1e9  # full power for the active UAV (the regression target ignores power)
        td.set(("agents","action"), q.argmax(-1)); return td
ev = make_env(cfg, num_envs=128, seed=12345)
for name, pol in (("greedy", Greedy()), ("random", build_algorithm(ev, to_structured(compose_config(["algo=random"])).algo, 1).policy), ("pursuit", build_algorithm(ev, to_structured(compose_config(["algo=pursuit"])).algo, 1).policy)):
    torch.manual_seed(12345)
    m, _ = evaluate(pol, ev, 12345)
    print(name, {k: round(m[k], 2) for k in ("error_m", "error_median_m", "crlb_m")})
