"""Every number the env produces is pinned: a fixed-seed rollout's outputs, bit for bit.

The digests in ``tests/data/env_pin.json`` were written from ``main`` (commit 5757225) before the
env step was optimised (issue 10, item 4); an optimisation of the step must leave them unchanged.
The rollout goes through TorchRL's ``step_and_maybe_reset`` (as the ``Collector`` does), crosses an
episode end, and includes a partial ``_reset``; three configurations cover the default and the
optional code paths (other trajectories, noise models, observation extensions, energy cap,
absolute yaw, Gauss-Newton refinement, early termination, another channel).

Float results can differ in the last bit between CPU instruction sets or torch builds, so the
pin is checked only where it was written (the digest file records where); elsewhere it is skipped.
Regenerate (only when a change of the env's numbers is intended): ``python tests/test_env_pin.py``.
"""

from __future__ import annotations

import hashlib
import json
import platform
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from uavtrack_rl.envs import compose_config, make_env

PIN_FILE = Path(__file__).parent / "data" / "env_pin.json"
NUM_ENVS = 16
STEPS = 40  # crosses the V = 30 episode end
PARTIAL_RESET_AT = 12  # half of the scenarios restart here
CONFIGS = {
    "default": ["env=s_curve"],
    "options": ["env=random", "env.obs.include_estimate=true", "env.obs.include_time=true",
                "env.noise.model=bistatic", "env.energy.flight_cap_j=500",
                "env.energy.include_blade_profile=true", "env.kinematics.yaw_mode=absolute",
                "env.localization.refine_steps=2", "env.trajectory.start_jitter_m=20"],
    "line_terminate": ["env=line", "env.reward.terminate_on_violation=true", "env.noise.model=fixed_snr",
                       "channel=dense_urban", "env.init.mode=distance", "env.reward.energy_weight=0.01",
                       "env.localization.stage2=false"],
}


def _where() -> dict[str, str]:
    return {"torch": torch.__version__, "machine": platform.machine(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability()}


def rollout_digests(overrides: list[str]) -> dict[str, dict[str, float | str]]:
    """``{key: {"sha256": ..., "sum": ...}}`` of every leaf the env wrote, stacked over the rollout."""
    env = make_env(compose_config(["recipe=paper", *overrides]), num_envs=NUM_ENVS, seed=3)  # the paper's env
    actions = torch.Generator().manual_seed(7)
    records: dict[str, list[torch.Tensor]] = {}

    def record(prefix: str, td: TensorDict) -> None:
        for key, value in td.items(True, True):
            name = "/".join((prefix, *((key,) if isinstance(key, str) else key)))
            records.setdefault(name, []).append(value.detach().clone())

    td = env.reset()
    record("reset", td)
    for step in range(STEPS):
        mask = td.get(("agents", "action_mask"))
        # uniform among the allowed actions, from a generator of its own
        scores = torch.rand(mask.shape, generator=actions).masked_fill(~mask, -1.0)
        td.set(("agents", "action"), scores.argmax(-1))
        out, td = env.step_and_maybe_reset(td)
        record("step", out.get("next"))
        record("carried", td)
        if step == PARTIAL_RESET_AT:
            partial = torch.zeros(NUM_ENVS, 1, dtype=torch.bool)
            partial[::2] = True
            td = env.reset(TensorDict({"_reset": partial}, [NUM_ENVS]))
            record("partial_reset", td)
    digests = {}
    for name, values in sorted(records.items()):
        stacked = torch.stack(values).contiguous()
        payload = f"{stacked.dtype}{tuple(stacked.shape)}".encode() + stacked.numpy().tobytes()
        digests[name] = {"sha256": hashlib.sha256(payload).hexdigest(),
                         "sum": float(stacked.double().sum())}
    return digests


def _pin() -> dict:
    return json.loads(PIN_FILE.read_text())


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_env_outputs_are_bit_identical_to_the_pinned_rollout(config):
    pin = _pin()
    if pin["where"] != _where():
        pytest.skip(f"pin written on {pin['where']}, this is {_where()}: last-bit float results may differ")
    expected = pin["configs"][config]
    actual = rollout_digests(CONFIGS[config])
    assert sorted(actual) == sorted(expected)  # the same keys, none added or lost
    changed = {k: (expected[k]["sum"], actual[k]["sum"]) for k in expected
               if actual[k]["sha256"] != expected[k]["sha256"]}
    assert not changed, f"env outputs changed (key: pinned sum, new sum): {changed}"


def test_env_outputs_do_not_depend_on_step_threads():
    """``env.step_threads`` only sets how many intra-op threads the step uses: the default (1) and
    torch's own count (0, here 2) give the same rollout, and the caller's count is restored."""
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        one = rollout_digests(["env=s_curve", "env.step_threads=1"])
        assert torch.get_num_threads() == 2
        inherited = rollout_digests(["env=s_curve", "env.step_threads=0"])
    finally:
        torch.set_num_threads(previous)
    assert one == inherited


def test_step_threads_must_be_non_negative():
    from uavtrack_rl.config import ConfigError

    with pytest.raises(ConfigError, match="env.step_threads=-1"):
        make_env(compose_config(["env.step_threads=-1"]), num_envs=2)


if __name__ == "__main__":
    PIN_FILE.parent.mkdir(exist_ok=True)
    PIN_FILE.write_text(json.dumps(
        {"where": _where(), "configs": {name: rollout_digests(o) for name, o in CONFIGS.items()}},
        indent=1, sort_keys=True) + "\n")
    print(f"wrote {PIN_FILE}")
