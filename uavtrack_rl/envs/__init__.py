"""Environments: the batched TorchRL env and its Gymnasium adapter."""

from uavtrack_rl.envs.factory import compose_config, make_env
from uavtrack_rl.envs.tracking import Measurement, UAVTrackingEnv

__all__ = ["UAVTrackingEnv", "Measurement", "make_env", "compose_config"]
