"""uavtrack-rl: a TorchRL extension for cooperative multi-UAV 3D target tracking (ZD-RL)."""

from importlib.resources import files
from pathlib import Path

__version__ = "0.1.0"


def _conf_dir() -> Path:
    """The Hydra config directory: ``uavtrack_rl/conf`` inside an installed wheel (the wheel maps the
    checkout's top-level ``conf/`` there), the top-level ``conf/`` of a source checkout."""
    installed = Path(str(files(__name__) / "conf"))
    if (installed / "config.yaml").is_file():
        return installed
    return Path(__file__).resolve().parent.parent / "conf"


#: The Hydra config directory (``config.yaml`` and its groups).
CONF_DIR = _conf_dir()
