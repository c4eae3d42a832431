"""uavtrack-rl: a TorchRL extension for cooperative multi-UAV 3D target tracking (ZD-RL)."""

from pathlib import Path

__version__ = "0.1.0"

#: The Hydra config directory. Shipped beside the package in a source checkout.
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
