"""Every number the env produces is pinned: a fixed-seed rollout's outputs, value by value.

The rollout goes through TorchRL's ``step_and_maybe_reset`` (as the ``Collector`` does), crosses an
episode end, and includes a partial ``_reset``; three configurations cover the default and the
optional code paths (other trajectories, noise models, observation extensions, energy cap,
absolute yaw, Gauss-Newton refinement, early termination, another channel). The actions come from
a generator of their own, uniform among the allowed actions (the mask is constant), so every CPU
flies the same moves from the same seeded starts, paths and noise draws.

What the pin holds (``tests/data/env_pin.json``): for every float output, its values in the
``DETAIL`` scenarios at every record (7 significant digits) and its sum over all scenarios at every
record; every discrete output (flags, counts, step counts) in full; and the sha256 of every leaf
with the machine that wrote them.

Why these tolerances. Two CPUs, or torch's kernels for two instruction sets
(``ATEN_CPU_CAPABILITY=default|avx2|avx512`` makes torch pick other kernels, like another CPU),
differ in the last bits of float32 elementwise functions (sin and cos in the kinematics, log and
sqrt in the noise draws, exp and log10 in the channel), and these differences propagate:

* Geometry and its smooth functions (UAV and target positions, headings, range sums, SNRs,
  energies, CRLB) get ``RTOL`` = 64 float32 epsilons of ``|x| + scale`` (``scale``: the mean
  ``|x|`` of that output, an absolute floor for values that cross zero, like a cosine). A position
  after 40 slots carries a few roundings per slot. Measured on this rollout, ``default`` against
  ``avx2`` kernels (AMD EPYC): at most 0.17 of this tolerance (BS SNR: shadowing through exp and
  log), 0.11 (CRLB, a float64 solve from float32 geometry), 0.05 (observations).
* The BS's estimate is a TSWLS solve whose condition number reaches about 1e3 (the failure bound
  ``cond_max``) for near-coplanar formations, so a last-bit change of its float32 inputs moves the
  estimate by up to that factor more, and heavy-tailed: the pin stores, per scenario and record,
  the solve's own sensitivity, the largest move of the estimate when every input (positions, range
  sums, variances) is scaled by ``1 + INPUT_EPS * eps * U(-1, 1)`` (``INPUT_EPS`` = 64, the
  inputs' tolerance above; ``PROBES`` draws). Median 3 cm, a few metres at the worst-conditioned
  slots, 392 m at one slot of ``options`` (whose Gauss-Newton refinement accepts or rejects a step
  there). An estimate that is the previous one (a failed solve keeps it) keeps the previous
  record's tolerance. ``error_m`` (``|d error| <= ||d estimate|| + ||d target||``), the reward
  (``-min(error, clip)``, exact penalty counts and a smooth energy term) and the observation's
  estimate columns get the same tolerance. Measured: the kernels moved the estimate by up to 4.6 cm,
  at most 1.4 times its sensitivity to a one-epsilon perturbation, 0.015 of its tolerance.
  The earlier digest pin (AVX512 kernels, another CPU) agrees with this rollout in every discrete
  total and within 0.6 % of the summed tolerance in every float total.
* Discrete outcomes (constraint violations, outages, localization failures, terminations, dones,
  step counts, actions, the action mask) must match exactly. That is sound because the writer
  checks that none is within its tolerance of flipping (pairwise and target distances against
  ``l_min``/``l_max``, the BS SNR against the outage threshold, the TSWLS failure tests under the
  perturbations above), refuses to write a pin where one is within 10x, and stores the margins.
  (The starts' rejection sampling also compares floats with thresholds; a flip there would change
  the random stream and every output after it, which this test reports.)

``python tests/test_env_pin.py --report`` prints, per output, the largest fraction of its tolerance
this machine uses (run it under each ``ATEN_CPU_CAPABILITY``).

The sha256 digests stay as a bit-for-bit check where they were written (same torch, machine, CPU
capability and CPU model): an optimisation of the step that should not change a number must leave
them unchanged there. Elsewhere that test is skipped, saying why.
Regenerate (only when a change of the env's numbers is intended): ``python tests/test_env_pin.py``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import uavtrack_rl.envs.tracking as tracking
from uavtrack_rl.envs import compose_config, make_env
from uavtrack_rl.sim.channel import outage_snr_threshold_db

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
DETAIL = (0, 4, 9)  # scenarios pinned element by element: 0 and 4 restart at the partial reset, 4 terminates
# early in ``line_terminate``, 9 runs to the episode end
EPS32 = float(torch.finfo(torch.float32).eps)
RTOL = 64 * EPS32  # geometry and its smooth functions (module docstring)
INPUT_EPS = 64  # the TSWLS inputs' tolerance, in float32 epsilons (relative)
PROBES = 8  # random perturbations per TSWLS solve
# Leaves that repeat another leaf bit for bit (checked exactly in the same process, not stored).
DUPLICATES = {"state": "agents/observation", "agents/reward": "reward"}
ESTIMATE_DERIVED = ("estimate", "error_m", "reward")


def _where() -> dict[str, str]:
    model = platform.processor()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.split(":")[0].strip() in ("model name", "Model", "Hardware"):
                model = line.split(":", 1)[1].strip()
                break
    return {"torch": torch.__version__, "machine": platform.machine(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cpu_model": model}


class _SolveProbe:
    """Wraps the env's ``tswls``: each call also measures the solve's sensitivity to its inputs.

    For every row, the largest move (m) of the float64 solve when every input is scaled by
    ``1 + INPUT_EPS * eps32 * U(-1, 1)``, over ``PROBES`` draws of a generator of its own (the env's
    stream is untouched), and whether any draw flips the ``failed`` flag.
    """

    def __init__(self):
        self.original = tracking.tswls
        self.generator = torch.Generator().manual_seed(11)
        self.calls: list[tuple[torch.Tensor, torch.Tensor]] = []

    def __call__(self, transmitter, receivers, range_sums, range_variances, **kwargs):
        sol = self.original(transmitter, receivers, range_sums, range_variances, **kwargs)
        inputs = [x.double() for x in (transmitter, receivers, range_sums, range_variances)]
        if kwargs.get("fallback") is not None:
            kwargs = {**kwargs, "fallback": kwargs["fallback"].double()}
        reference = self.original(*inputs, **kwargs)
        moved = torch.zeros(transmitter.shape[0], dtype=torch.float64)
        flipped = torch.zeros(transmitter.shape[0], dtype=torch.bool)
        for _ in range(PROBES):
            noisy = [x * (1 + INPUT_EPS * EPS32 * (2 * torch.rand(x.shape, generator=self.generator,
                                                                  dtype=torch.float64) - 1)) for x in inputs]
            probe = self.original(*noisy, **kwargs)
            moved = torch.maximum(moved, (probe.position - reference.position).norm(dim=-1))
            flipped |= probe.failed != reference.failed
        self.calls.append((moved, flipped | (reference.failed != sol.failed)))
        return sol

    @contextlib.contextmanager
    def installed(self):
        tracking.tswls = self
        try:
            yield self
        finally:
            tracking.tswls = self.original


def rollout(overrides: list[str]) -> dict:
    """The rollout's records: ``{"leaves": {name: (R, E, ...) array}, "estimate_tol_m": {prefix: (R, E)},
    "margins": {...}}``; names are ``prefix/leaf`` with prefix ``reset``, ``step``, ``carried`` (the
    root after ``step_and_maybe_reset``) or ``partial_reset``."""
    cfg = compose_config(["recipe=paper", *overrides])  # the paper's env
    env = make_env(cfg, num_envs=NUM_ENVS, seed=3)
    actions = torch.Generator().manual_seed(7)
    records: dict[str, list[torch.Tensor]] = {}
    tolerances: dict[str, list[torch.Tensor]] = {}
    flips = 0
    estimate_tol = torch.zeros(NUM_ENVS, dtype=torch.float64)  # of the scenarios' current estimates
    estimate = None

    def solved(rows: torch.Tensor, td: TensorDict, *, reset: bool) -> None:
        """Update ``estimate_tol`` for ``rows``, which the oldest pending ``tswls`` call solved (if any
        row); at a step, a row whose estimate is bitwise the previous one keeps its tolerance."""
        nonlocal estimate, flips
        new = td.get("estimate").detach().clone()
        if rows.numel():
            moved, flipped = probe.calls.pop(0)
            flips += int(flipped.sum())
            kept = torch.zeros_like(flipped) if reset else (new[rows] == estimate[rows]).all(-1)
            estimate_tol[rows] = torch.where(kept, estimate_tol[rows], moved)
            if estimate is None:
                estimate = new
            estimate[rows] = new[rows]  # a partial reset's output is empty on the other rows

    def record(prefix: str, td: TensorDict) -> None:
        for key, value in td.items(True, True):
            name = "/".join((prefix, *((key,) if isinstance(key, str) else key)))
            records.setdefault(name, []).append(value.detach().clone())
        tolerances.setdefault(prefix, []).append(estimate_tol.clone())

    all_rows = torch.arange(NUM_ENVS)
    with _SolveProbe().installed() as probe:
        td = env.reset()
        solved(all_rows, td, reset=True)
        record("reset", td)
        for step in range(STEPS):
            mask = td.get(("agents", "action_mask"))
            # uniform among the allowed actions, from a generator of its own
            scores = torch.rand(mask.shape, generator=actions).masked_fill(~mask, -1.0)
            td.set(("agents", "action"), scores.argmax(-1))
            out, td = env.step_and_maybe_reset(td)
            nxt = out.get("next")
            solved(all_rows, nxt, reset=False)
            record("step", nxt)
            solved(nxt.get("done").reshape(-1).nonzero().squeeze(-1), td, reset=True)
            record("carried", td)
            assert not probe.calls
            if step == PARTIAL_RESET_AT:
                partial = torch.zeros(NUM_ENVS, 1, dtype=torch.bool)
                partial[::2] = True
                td = env.reset(TensorDict({"_reset": partial}, [NUM_ENVS]))
                solved(partial.reshape(-1).nonzero().squeeze(-1), td, reset=True)
                record("partial_reset", td)
    leaves = {name: torch.stack(values).numpy() for name, values in sorted(records.items())}
    return {"leaves": leaves, "estimate_tol_m": {p: torch.stack(v).numpy() for p, v in tolerances.items()},
            "margins": _margins(cfg, leaves, flips), "mask": env._action_mask[0].numpy(),
            "estimate_columns": slice(6, 9) if cfg.env.obs.include_estimate else None,
            "position_scale": cfg.env.obs.position_scale}


def _margins(cfg, leaves: dict[str, np.ndarray], tswls_flips: int) -> dict[str, float]:
    """How far the rollout's discrete outcomes are from flipping, in units of their tolerance."""
    c, scale = cfg.env.constraints, cfg.env.obs.position_scale
    worst_distance = np.inf
    for prefix in ("reset", "step", "partial_reset"):
        pos = leaves[f"{prefix}/agents/observation"][..., 0:3].astype(np.float64) / scale  # (R, E, A, 3)
        target = leaves[f"{prefix}/target_position"].astype(np.float64)[:, :, None]
        pairs = np.linalg.norm(pos[:, :, :, None] - pos[:, :, None], axis=-1)
        iu = np.triu_indices(pos.shape[2], 1)
        d = np.concatenate([np.linalg.norm(pos - target, axis=-1), pairs[:, :, iu[0], iu[1]]], axis=-1)
        tol = 2 * RTOL * (np.abs(pos).max(-1).max(-1, keepdims=True) + np.abs(target).max())  # both ends
        gap = np.minimum(np.abs(d - c.l_min_m), np.abs(d - c.l_max_m)) / tol
        worst_distance = min(worst_distance, float(gap.min()))
    link = cfg.env.link
    threshold = outage_snr_threshold_db(payload_bits=link.payload_bits, bandwidth_hz=cfg.env.sensing.bandwidth_hz,
                                        deadline_s=link.deadline_s)
    worst_outage = np.inf
    for prefix in ("reset", "step", "partial_reset"):
        snr = leaves[f"{prefix}/bs_snr_db"].astype(np.float64)
        tol = RTOL * (np.abs(snr) + np.abs(snr).mean())
        worst_outage = min(worst_outage, float((np.abs(snr - threshold) / tol).min()))
    return {"distance_constraints": worst_distance, "outage": worst_outage, "tswls_failure_flips": tswls_flips}


def _leaf(name: str) -> str:
    return name.split("/", 1)[1]


def _is_discrete(values: np.ndarray, leaf: str) -> bool:
    return values.dtype.kind in "bi" or leaf in ("violations", "altitude_violations")


def _stored(rec: dict) -> dict[str, np.ndarray]:
    """The leaves the pin holds, ``(R, E, ...)``: duplicates dropped (checked in `_check_in_process`),
    the action mask as its count of allowed actions summed over the scenarios ``(R, A)`` (each row
    is checked in `_check_in_process`), the actions (the harness's own draws) summed likewise,
    ``carried`` only on the scenarios that restarted ``(n, ...)`` (elsewhere it equals the step's
    output)."""
    leaves, out = rec["leaves"], {}
    done = leaves["step/done"].reshape(STEPS, NUM_ENVS)
    for name, values in leaves.items():
        leaf = _leaf(name)
        if leaf in DUPLICATES:
            continue
        if leaf == "agents/action_mask":
            values = values.sum((1, 3))
        elif leaf == "agents/action":
            values = values.sum(1)
        elif name.startswith("carried/"):
            values = values[done]
        out[name] = values
    return out


def _check_in_process(rec: dict) -> None:
    """The exact identities within one rollout: the same tensors or plain copies, on any CPU."""
    leaves = rec["leaves"]
    done = leaves["step/done"].reshape(STEPS, NUM_ENVS)
    for name, values in leaves.items():
        prefix, leaf = name.split("/", 1)
        if leaf == "state":  # the observation, flattened over the agents
            obs = leaves[f"{prefix}/agents/observation"]
            assert np.array_equal(values, obs.reshape(values.shape)), name
        elif leaf == "agents/reward":  # the team reward, one copy per agent
            team = leaves[f"{prefix}/reward"][:, :, None, :]
            assert np.array_equal(values, np.broadcast_to(team, values.shape)), name
        elif leaf == "agents/action_mask":  # the constant mask (a partial reset leaves the other rows empty)
            assert ((values == rec["mask"]).all(-1) | ~values.any(-1)).all(), name
        if prefix == "carried" and f"step/{leaf}" in leaves:
            assert np.array_equal(values[~done], leaves[f"step/{leaf}"][~done]), (
                f"{name} differs from step/{leaf} on a scenario that did not restart")


def _full(name: str) -> bool:
    """Stored element by element (else: the ``DETAIL`` scenarios and the per-record sums)."""
    return name.startswith("carried/") or _leaf(name) in ("agents/action_mask", "agents/action")


def _summary(name: str, values: np.ndarray) -> dict:
    """A stored leaf: bools as a string of 0/1, integers and counts in full, floats to 7 significant
    digits (a rounding of at most 1/15 of ``RTOL``) in full or as ``DETAIL`` values and sums."""
    head = {"dtype": str(values.dtype), "shape": list(values.shape)}
    if values.dtype == np.bool_:
        return {**head, "bits": "".join("01"[int(x)] for x in values.ravel())}
    if _is_discrete(values, _leaf(name)):
        return {**head, "values": values.astype(np.int64).ravel().tolist()}
    wide = values.astype(np.float64)
    kept = values if _full(name) else values[:, list(DETAIL)]
    out = {**head, "scale": float(f"{np.abs(wide).mean():.6g}"), "values": [float(f"{x:.7g}") for x in kept.ravel()]}
    if not _full(name):
        out["sum"] = [float(f"{x:.9g}") for x in wide.sum(axis=1).ravel()]
    return out


def _pinned_values(pin: dict) -> np.ndarray:
    if "bits" in pin:
        return np.frombuffer(pin["bits"].encode(), dtype=np.uint8) == ord("1")
    return np.array(pin["values"])


def _tolerance(rec: dict, name: str, actual: np.ndarray, scale: float, estimate_tol: np.ndarray) -> np.ndarray:
    """Per-element tolerance of ``actual`` ``(R, E, ...)`` (module docstring)."""
    leaf = _leaf(name)
    tol = RTOL * (np.abs(actual.astype(np.float64)) + scale)
    est = estimate_tol.reshape(estimate_tol.shape + (1,) * (actual.ndim - estimate_tol.ndim))
    if leaf in ESTIMATE_DERIVED:
        tol = tol + est
    elif leaf == "agents/observation" and rec["estimate_columns"] is not None:
        tol[..., rec["estimate_columns"]] += est * rec["position_scale"]
    return np.maximum(tol, np.finfo(np.float64).tiny)  # an output that is all zeros must stay zero


def compare(rec: dict, pinned: dict) -> tuple[list[str], dict[str, float]]:
    """Mismatches against the pin, and per float leaf the largest fraction of its tolerance used."""
    stored = _stored(rec)
    problems, used = [], {}
    if sorted(stored) != sorted(pinned["leaves"]):
        problems.append(f"leaves added {sorted(set(stored) - set(pinned['leaves']))}, "
                        f"lost {sorted(set(pinned['leaves']) - set(stored))}")
    if rec["mask"].astype(np.int64).ravel().tolist() != pinned["mask"]:
        problems.append("action mask changed")
    done = stored["step/done"].reshape(STEPS, NUM_ENVS)
    for name in sorted(set(stored) & set(pinned["leaves"])):
        values, pin = stored[name], pinned["leaves"][name]
        if list(values.shape) != pin["shape"] or str(values.dtype) != pin["dtype"]:
            problems.append(f"{name}: {values.dtype}{list(values.shape)}, pinned {pin['dtype']}{pin['shape']}")
            continue
        if "bits" in pin or "scale" not in pin:  # discrete: exactly
            where = np.argwhere(values != _pinned_values(pin).reshape(values.shape))
            if where.size:
                problems.append(f"{name}: a discrete outcome differs at {where[:5].tolist()} (of {values.shape})")
            continue
        prefix = name.split("/", 1)[0]
        estimate_tol = np.array(pinned["estimate_tol_m"][prefix])
        if prefix == "carried":  # the restarted rows only
            estimate_tol = estimate_tol[done]
        tol = _tolerance(rec, name, values, pin["scale"], estimate_tol)
        kept, kept_tol = (values, tol) if _full(name) else (values[:, list(DETAIL)], tol[:, list(DETAIL)])
        kept = kept.astype(np.float64)
        expected = _pinned_values(pin).reshape(kept.shape)
        gap = np.abs(kept - expected) / kept_tol
        worst = float(gap.max(initial=0.0))  # NaN propagates
        if "sum" in pin:
            sums = values.astype(np.float64).sum(1)
            worst = max(worst, float((np.abs(sums - np.array(pin["sum"]).reshape(sums.shape)) / tol.sum(1)).max()))
        used[name] = worst
        if not worst <= 1.0:
            at = np.unravel_index(np.argmax(np.nan_to_num(gap, nan=np.inf)), gap.shape)
            where = (f"at {tuple(int(i) for i in at)} of the stored {kept.shape}: {kept[at]!r}, pinned {expected[at]!r}"
                     if not gap[at] <= 1.0 else "in a per-record sum over the scenarios")
            problems.append(f"{name}: off by {worst:.3g} x its tolerance {where}")
    return problems, used


def digests(rec: dict) -> dict[str, str]:
    out = {}
    for name, values in rec["leaves"].items():
        payload = f"{values.dtype}{values.shape}".encode() + np.ascontiguousarray(values).tobytes()
        out[name] = hashlib.sha256(payload).hexdigest()
    return out


def _pin() -> dict:
    return json.loads(PIN_FILE.read_text())


@pytest.fixture(scope="module")
def rollouts() -> dict[str, dict]:
    return {name: rollout(overrides) for name, overrides in CONFIGS.items()}


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_env_outputs_match_the_pinned_rollout(config, rollouts):
    rec = rollouts[config]
    _check_in_process(rec)
    problems, _ = compare(rec, _pin()["configs"][config])
    assert not problems, f"env outputs changed ({config}):\n" + "\n".join(problems)


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_env_outputs_are_bit_identical_where_the_pin_was_written(config, rollouts):
    pin = _pin()
    if pin["where"] != _where():
        pytest.skip(f"digests written on {pin['where']}, this is {_where()}: last-bit float results differ "
                    "between CPUs and kernels; the value comparison above holds here")
    actual, expected = digests(rollouts[config]), pin["digests"][config]
    assert sorted(actual) == sorted(expected)
    changed = sorted(k for k in expected if actual[k] != expected[k])
    assert not changed, f"env outputs changed in their last bits: {changed}"


def test_pinned_discrete_outcomes_are_far_from_their_thresholds():
    """The exact comparison of discrete outcomes is sound: none is within its tolerance of flipping."""
    for config, pinned in _pin()["configs"].items():
        m = pinned["margins"]
        assert m["tswls_failure_flips"] == 0, config
        assert m["distance_constraints"] > 1 and m["outage"] > 1, (config, m)


def test_env_outputs_do_not_depend_on_step_threads():
    """``env.step_threads`` only sets how many intra-op threads the step uses: the default (1) and
    torch's own count (0, here 2) give the same rollout bit for bit (the env's ops are elementwise or
    reduce within a row: the same kernels on the same inputs in one process), and the caller's
    count is restored."""
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        one = rollout(["env=s_curve", "env.step_threads=1"])
        assert torch.get_num_threads() == 2
        inherited = rollout(["env=s_curve", "env.step_threads=0"])
    finally:
        torch.set_num_threads(previous)
    assert digests(one) == digests(inherited)


def test_step_threads_must_be_non_negative():
    from uavtrack_rl.config import ConfigError

    with pytest.raises(ConfigError, match="env.step_threads=-1"):
        make_env(compose_config(["env.step_threads=-1"]), num_envs=2)


def _write() -> None:
    configs, all_digests = {}, {}
    for name, overrides in CONFIGS.items():
        rec = rollout(overrides)
        _check_in_process(rec)
        margins = rec["margins"]
        if margins["tswls_failure_flips"] or not (margins["distance_constraints"] > 10 and margins["outage"] > 10):
            raise SystemExit(f"{name}: a discrete outcome is within 10x its tolerance of flipping ({margins}): "
                             "pick another seed")
        configs[name] = {
            "leaves": {k: _summary(k, v) for k, v in _stored(rec).items()},
            "estimate_tol_m": {p: [[float(f"{x:.3g}") for x in row] for row in v]
                               for p, v in rec["estimate_tol_m"].items()},
            "mask": rec["mask"].astype(int).ravel().tolist(),
            "margins": {k: (float(f"{v:.4g}") if isinstance(v, float) else v) for k, v in margins.items()},
        }
        all_digests[name] = digests(rec)
    PIN_FILE.parent.mkdir(exist_ok=True)
    PIN_FILE.write_text(json.dumps({"where": _where(), "detail_scenarios": list(DETAIL), "configs": configs,
                                    "digests": all_digests}, sort_keys=True, separators=(",", ":")) + "\n")
    print(f"wrote {PIN_FILE} ({PIN_FILE.stat().st_size / 1e3:.0f} kB)")


def _report() -> None:
    """Per leaf, the largest fraction of its tolerance this machine's rollout uses against the pin."""
    print(f"this is {_where()}")
    pin = _pin()
    for name, overrides in CONFIGS.items():
        problems, used = compare(rollout(overrides), pin["configs"][name])
        for leaf, fraction in sorted(used.items(), key=lambda kv: -kv[1])[:8]:
            print(f"{name:15s} {leaf:34s} {fraction:.3g}")
        print(f"{name:15s} margins {pin['configs'][name]['margins']}; problems: {problems or 'none'}")


if __name__ == "__main__":
    _report() if "--report" in sys.argv[1:] else _write()
