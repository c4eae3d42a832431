"""keep_freed_memory: freed temporaries stay in the heap (no page faults on reuse), numbers unchanged."""

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")

_PROBE = textwrap.dedent("""
    import resource, sys, torch
    from uavtrack_rl.algorithms import build_algorithm
    from uavtrack_rl.config import to_structured
    from uavtrack_rl.envs import compose_config, make_env
    from uavtrack_rl.training.loops import BUFFER_KEYS
    from uavtrack_rl.training.runtime import keep_freed_memory
    if sys.argv[1] == "tuned":
        assert keep_freed_memory()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = to_structured(compose_config(["algo=zdrl", "env=s_curve", "recipe=paper"]))
    env = make_env(cfg, num_envs=256, seed=0)
    algo = build_algorithm(env, cfg.algo, total_frames=10**6)
    batch = env.rollout(2, algo.exploration_policy).reshape(-1)[:512].select(*BUFFER_KEYS)
    optim = torch.optim.Adam(algo.loss.parameters(), lr=1e-3)
    def update():
        loss = algo.loss(batch.clone())["loss"]
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        return float(loss)
    for _ in range(3):
        update()
    faults, losses = [], []
    for _ in range(10):
        start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        losses.append(update())
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
    print(" ".join(map(str, faults)), "|", repr(losses))
""")


def _probe(mode: str) -> tuple[list[int], str]:
    """One process's page faults of each of ten updates, and its ten losses (repr)."""
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    faults, losses = out.stdout.strip().splitlines()[-1].split(" | ", 1)
    return [int(f) for f in faults.split()], losses


def _pooled_median(mode: str, processes: int = 3) -> tuple[float, list[str]]:
    """The median faults per update over ``processes`` processes' ten updates each, and their losses."""
    probes = [_probe(mode) for _ in range(processes)]
    faults = sorted(f for per_update, _ in probes for f in per_update)
    return faults[len(faults) // 2], [losses for _, losses in probes]


def test_zdrl_updates_stop_page_faulting_and_compute_the_same_losses():
    """Faults per update: the median over the updates, so that a burst outside the allocator during
    one update does not decide it (once in a CI clone the mean of ten was 245 tuned against 1,846).
    glibc's default thresholds adapt to the freed blocks, so a default process's updates vary
    (per update 0-3,600 faults; one CI clone's process had a median of 160 over its ten, four
    processes here 701-3,061): each side is the median of 30 updates pooled over three processes."""
    default_faults, default_losses = _pooled_median("default")
    tuned_faults, tuned_losses = _pooled_median("tuned")
    assert len(set(default_losses)) == 1  # every process computes the same ten losses
    # one 4 KiB page per fault: ZD-RL's 5 MiB weight gather alone is 1,280 pages
    assert default_faults > 500  # glibc's defaults: the update's temporaries are faulted in again
    assert tuned_faults < 0.1 * default_faults  # tuned: freed blocks are reused
    assert tuned_losses == default_losses  # the same ten losses, to the last digit


def test_keep_freed_memory_is_idempotent():
    from uavtrack_rl.training.runtime import keep_freed_memory

    assert keep_freed_memory() is keep_freed_memory()
