"""What the teacher's large-margin term costs per gradient step (issue 10, sixth session).

ZD-RL and VDN, batch 512 (one collected step of 512 scenarios of the default recipe's env, the
taken actions as labels), Adam, 2 threads: the median of 7 alternated rounds of 20 steps with
``algo.teacher=none`` and ``planner``. ``TeacherMarginLoss`` runs the online network a second time
for every action's value, so the difference is about one more forward and backward of the per-UAV
nets. Run: ``python benchmarks/teacher_cost.py``.
"""
import time, torch
from uavtrack_rl.algorithms import build_algorithm
from uavtrack_rl.config import to_structured
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.objectives import total_loss
from uavtrack_rl.objectives.teacher import TEACHER_ACTION
torch.set_num_threads(2)
torch.manual_seed(0)
from uavtrack_rl.training.runtime import keep_freed_memory
keep_freed_memory()


def make_step(method: str, teacher: str):
    cfg = to_structured(compose_config([f"algo={method}", f"algo.teacher={teacher}", "num_envs=512"]))
    env = make_env(cfg, num_envs=512, seed=0)
    algo = build_algorithm(env, cfg.algo, 10_000)
    td = env.step(algo.exploration_policy(env.reset()))
    if TEACHER_ACTION not in td.keys(True):
        td.set(TEACHER_ACTION, td.get(("agents", "action")))
    opt = torch.optim.Adam(algo.loss.parameters(), lr=5e-4)

    def step():
        out = algo.loss(td)
        opt.zero_grad()
        total_loss(out).backward()
        opt.step()
    return step


for method in ("zdrl", "vdn"):
    steps = {teacher: make_step(method, teacher) for teacher in ("none", "planner")}
    times = {teacher: [] for teacher in steps}
    for step in steps.values():
        for _ in range(10):
            step()
    for _ in range(7):  # alternated rounds: the machine's speed drifts
        for teacher, step in steps.items():
            t = time.perf_counter()
            for _ in range(20):
                step()
            times[teacher].append((time.perf_counter() - t) / 20 * 1e3)
    none, planner = (sorted(times[k])[3] for k in ("none", "planner"))
    print(f"{method} ms per step: no teacher {none:.2f}, teacher {planner:.2f} (+{planner - none:.2f}, "
          f"x{planner / none:.2f})")
