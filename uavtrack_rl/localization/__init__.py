"""Target localisation at the BS (docs/model.md §6).

* `tswls`: two-stage weighted least squares from bistatic range sums, with failure detection and
  fallback (docs/model.md §6.1, §6.4); the paper's estimator and the default (``localization=tswls``);
* `ml_localize`: robust per-slot maximum likelihood (Levenberg-Marquardt from several candidates,
  residual gate, motion-aware choice; docs/model.md §6.5, ``localization=ml``);
* `track_step`, `init_track`: a constant-velocity iterated EKF fed by the range sums
  (``localization=tracking``), with its yardstick `pcrlb_init` / `pcrlb_step` (posterior CRLB);
* `crlb_rmse`, `fisher_information`, `range_sum_jacobian`: the Cramer-Rao bound (docs/model.md §6.2);
* `theorem2_error`, `lemma2_bound`: the paper's section IV results (docs/model.md §6.3).
"""

from .crlb import DEFAULT_MAX_RMSE_M, crlb_rmse, fisher_information, range_sum_jacobian
from .estimator import (
    DEFAULT_COND_MAX,
    DEFAULT_MAX_RANGE_RATIO,
    DEFAULT_RIDGE,
    TSWLSResult,
    tswls,
)
from .robust import RobustResult, chi_square_quantile, ml_localize
from .theory import LEMMA2_GEOMETRY_FACTOR, lemma2_bound, theorem2_error
from .tracking import (
    CVCovariance,
    TrackResult,
    TrackState,
    init_track,
    pcrlb_init,
    pcrlb_step,
    position_rmse,
    track_step,
)

__all__ = [
    "CVCovariance",
    "DEFAULT_COND_MAX",
    "DEFAULT_MAX_RANGE_RATIO",
    "DEFAULT_MAX_RMSE_M",
    "DEFAULT_RIDGE",
    "LEMMA2_GEOMETRY_FACTOR",
    "RobustResult",
    "TSWLSResult",
    "TrackResult",
    "TrackState",
    "chi_square_quantile",
    "crlb_rmse",
    "fisher_information",
    "init_track",
    "lemma2_bound",
    "ml_localize",
    "pcrlb_init",
    "pcrlb_step",
    "position_rmse",
    "range_sum_jacobian",
    "theorem2_error",
    "track_step",
    "tswls",
]
