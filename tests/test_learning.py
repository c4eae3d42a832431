"""Learning improves on random with a CI-sized, seeded budget (``preset=ci_learn``, s_curve).

The bar (issues 3 and 6): ZD-RL, VDN, QTRAN and MAPPO each cut the mean evaluation error by at least
20 % relative to the random policy on the same evaluation scenarios. Pursuit's figure is printed beside them.
"""

from __future__ import annotations

import pytest

from uavtrack_rl.envs import compose_config
from uavtrack_rl.training import Trainer


@pytest.mark.slow
@pytest.mark.parametrize("method", ["zdrl", "vdn", "qtran", "mappo"])
def test_learning_beats_random_by_20_percent(method, tmp_path):
    results = Trainer(compose_config([f"algo={method}", "preset=ci_learn"]), tmp_path).train()
    random_err = results["reference"]["random"]["error_m"]
    pursuit_err = results["reference"]["pursuit"]["error_m"]
    learned = results["eval"]["error_m"]
    print(f"{method}: learned {learned:.1f} m (median {results['eval']['error_median_m']:.1f} m), "
          f"random {random_err:.1f} m, pursuit {pursuit_err:.1f} m, {results['iterations']} iterations")
    assert learned <= 0.8 * random_err
