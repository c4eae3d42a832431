"""Pure batched physics (docs/model.md §2-§8): tensors in, tensors out, batched over scenarios ``E`` (and agents).

Nothing here knows about learning or TorchRL; the environment composes these functions.
"""

from uavtrack_rl.sim.channel import (
    BSLink,
    bs_link,
    elevation_deg,
    free_space_loss_db,
    los_probability,
    outage_snr_threshold_db,
)
from uavtrack_rl.sim.energy import capped_speed, flight_energy, flight_power
from uavtrack_rl.sim.kinematics import YAW_MODES, direction_vector, distance, step_uavs, wrap_angle
from uavtrack_rl.sim.ranging import (
    NOISE_MODELS,
    bistatic_calibration,
    noise_power_w,
    range_variance,
    sensing_snr,
    toa_constant_m2,
    transmission_time,
    transmit_energy,
)
from uavtrack_rl.sim.trajectories import (
    TRAJECTORIES,
    c_curve_trajectory,
    line_trajectory,
    make_trajectory,
    random_trajectory,
    s_curve_trajectory,
)

__all__ = [
    "BSLink",
    "NOISE_MODELS",
    "TRAJECTORIES",
    "YAW_MODES",
    "bistatic_calibration",
    "bs_link",
    "c_curve_trajectory",
    "capped_speed",
    "direction_vector",
    "distance",
    "elevation_deg",
    "flight_energy",
    "flight_power",
    "free_space_loss_db",
    "line_trajectory",
    "los_probability",
    "make_trajectory",
    "noise_power_w",
    "outage_snr_threshold_db",
    "random_trajectory",
    "range_variance",
    "s_curve_trajectory",
    "sensing_snr",
    "step_uavs",
    "toa_constant_m2",
    "transmission_time",
    "transmit_energy",
    "wrap_angle",
]
