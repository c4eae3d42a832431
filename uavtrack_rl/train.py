"""Train one method on one scenario: ``python -m uavtrack_rl.train algo=zdrl env=s_curve`` (``-m``
sweeps), also ``uavtrack-train ...`` and ``python train.py ...`` in a checkout.

A run writes into its Hydra run directory: TensorBoard events, ``checkpoint.pt``, ``results.json``.
Continue a killed run with ``python -m uavtrack_rl.train resume=<run dir>``. A bad config value
(or override) stops the command with one line on stderr naming the key, the value and what is
allowed, and exit status 2; ``HYDRA_FULL_ERROR=1`` shows the full traceback instead.
"""

from __future__ import annotations

import contextlib
import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from uavtrack_rl import CONF_DIR
from uavtrack_rl.config import one_line_errors


#: Whether a bad config value ends the command with one line (set by :func:`main`, unless the user
#: asked for ``HYDRA_FULL_ERROR=1``); False where Hydra's task runs without :func:`main`.
_ONE_LINE = False


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def _train(cfg: DictConfig) -> float:
    from uavtrack_rl.training import run

    hydra_cfg = HydraConfig.get()
    choices = {k: v for k, v in hydra_cfg.runtime.choices.items() if not k.startswith("hydra") and v is not None}
    # caught here, inside the task, as Hydra would print a line of its own for a failed job
    with one_line_errors(sys.argv[1:]) if _ONE_LINE else contextlib.nullcontext():
        results = run(cfg, hydra_cfg.runtime.output_dir, choices=choices)
    runs = results if isinstance(results, list) else [results]  # train.num_seeds > 1: one per seed
    for res in runs:
        print(("" if len(runs) == 1 else f"seed {res['seed']} ")
              + f"final eval: mean error {res['eval']['error_m']:.2f} m, median {res['eval']['error_median_m']:.2f} m, "
              f"CRLB {res['eval']['crlb_m']:.2f} m | "
              + ", ".join(f"{name} {ref['error_m']:.2f} m" for name, ref in res["reference"].items()))
    return sum(res["eval"]["error_m"] for res in runs) / len(runs)  # a sweeper's objective: the seeds' mean


def main() -> None:
    """The command line (``uavtrack-train``, ``python -m uavtrack_rl.train``, ``python train.py``)."""
    global _ONE_LINE
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        _train()
        return
    _ONE_LINE = True
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra re-raises its composition errors, reported here in one line
    try:
        with one_line_errors(sys.argv[1:]):
            _train()
    finally:
        os.environ.pop("HYDRA_FULL_ERROR", None)
        _ONE_LINE = False


if __name__ == "__main__":
    main()
