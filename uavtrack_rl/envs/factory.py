"""Build the environment from the composed Hydra root config (``conf/config.yaml``)."""

from __future__ import annotations

from typing import Any

import torch

from uavtrack_rl.config import ChannelConfig, EnvConfig, to_structured
from uavtrack_rl.envs.tracking import UAVTrackingEnv


def make_env(cfg: Any, num_envs: int | None = None, device: Any = None, seed: int | None = None,
             dtype: torch.dtype = torch.float32, scenario_copies: int = 1) -> UAVTrackingEnv:
    """:class:`UAVTrackingEnv` from a root config (``DictConfig`` or :class:`~uavtrack_rl.config.RootConfig`).

    ``num_envs``, ``device`` and ``seed`` default to the config's ``num_envs``, ``device``, ``seed``.
    ``scenario_copies``: see :class:`UAVTrackingEnv`. The ``env`` and ``channel`` nodes are validated (types by the schema, ranges by
    :func:`uavtrack_rl.config.validate_env_config`) before anything is built.
    """
    env_cfg = to_structured(cfg.env, EnvConfig, "env")
    channel_cfg = to_structured(cfg.channel, ChannelConfig, "channel")
    num_envs = int(cfg.num_envs if num_envs is None else num_envs)
    device = cfg.device if device is None else device
    seed = int(cfg.seed if seed is None else seed)
    return UAVTrackingEnv(env_cfg, channel_cfg, num_envs=num_envs, device=device, seed=seed, dtype=dtype,
                          scenario_copies=scenario_copies)


def compose_config(overrides: list[str] | None = None) -> Any:
    """Compose ``conf/config.yaml`` with Hydra override strings, outside a Hydra app."""
    from hydra import compose, initialize_config_dir

    from uavtrack_rl import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides or []))
