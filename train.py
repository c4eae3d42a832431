"""Train one method on one scenario: ``python train.py algo=zdrl env=s_curve`` (``-m`` sweeps).

A run writes into its Hydra run directory: TensorBoard events, ``checkpoint.pt``, ``results.json``.
Continue a killed run with ``python train.py resume=<run dir>``.
"""

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import uavtrack_rl.config  # noqa: F401  (registers the config schema before Hydra composes)


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from uavtrack_rl.training import run

    hydra_cfg = HydraConfig.get()
    choices = {k: v for k, v in hydra_cfg.runtime.choices.items() if not k.startswith("hydra") and v is not None}
    results = run(cfg, hydra_cfg.runtime.output_dir, choices=choices)
    print(f"final eval: mean error {results['eval']['error_m']:.2f} m, median {results['eval']['error_median_m']:.2f} m, "
          f"CRLB {results['eval']['crlb_m']:.2f} m | "
          + ", ".join(f"{name} {ref['error_m']:.2f} m" for name, ref in results["reference"].items()))
    return results["eval"]["error_m"]


if __name__ == "__main__":
    main()
