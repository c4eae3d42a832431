"""Target localisation at the BS (SPEC 6).

* `tswls`: two-stage weighted least squares from bistatic range sums, with failure detection and
  fallback (SPEC 6.1, 6.4);
* `crlb_rmse`, `fisher_information`, `range_sum_jacobian`: the Cramer-Rao bound (SPEC 6.2);
* `theorem2_error`, `lemma2_bound`: the paper's section IV results (SPEC 6.3).
"""

from .crlb import DEFAULT_MAX_RMSE_M, crlb_rmse, fisher_information, range_sum_jacobian
from .estimator import (
    DEFAULT_COND_MAX,
    DEFAULT_MAX_RANGE_RATIO,
    DEFAULT_RIDGE,
    TSWLSResult,
    tswls,
)
from .theory import LEMMA2_GEOMETRY_FACTOR, lemma2_bound, theorem2_error

__all__ = [
    "DEFAULT_COND_MAX",
    "DEFAULT_MAX_RANGE_RATIO",
    "DEFAULT_MAX_RMSE_M",
    "DEFAULT_RIDGE",
    "LEMMA2_GEOMETRY_FACTOR",
    "TSWLSResult",
    "crlb_rmse",
    "fisher_information",
    "lemma2_bound",
    "range_sum_jacobian",
    "theorem2_error",
    "tswls",
]
