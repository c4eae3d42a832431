"""Train one method on one scenario from a checkout: ``python train.py algo=zdrl env=s_curve``.

The same as ``python -m uavtrack_rl.train`` and ``uavtrack-train`` (:mod:`uavtrack_rl.train`).
"""

from uavtrack_rl.train import main

if __name__ == "__main__":
    main()
