"""One force lag from all the contacts of a recording, with its uncertainty.

Each contact's fit (:func:`legdrop_analysis.alignment.estimate_force_lag`)
gives a lag and its standard error. The force path's lag is one property of
the bench, so the contacts' fits are pooled (:class:`LagPool`): weighted by
their inverse variances, checked for consistency (their chi-square against
its degrees of freedom), and where they scatter more than their errors say,
the excess is taken as a spread of the lag from contact to contact (a
random-effects pool, DerSimonian and Laird): the weights then include it,
and the uncertainty of the lag used for one contact is the pooled standard
error and that spread together. A fit far outside the rest (beyond
``outlier_sigmas`` of its error and the fits' robust spread, from their
median) is left out, and counted.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.alignment import LagFit


@dataclass(frozen=True)
class PooledLag:
    """The recording's force lag so far.

    - lag_s: the pooled lag (s, > 0: force stamped late);
    - std_s: its standard uncertainty as the lag of one contact:
      sqrt(standard_error_s^2 + spread_s^2);
    - standard_error_s: of the pooled mean; spread_s: the contact-to-contact
      spread beyond the fits' own errors (0 when they agree);
    - chi2_per_dof: the fits' scatter against their errors (about 1 when
      consistent; NaN with one fit);
    - fits: accepted fits pooled; left_out: fits left out as far outside.
    """

    lag_s: float
    std_s: float
    standard_error_s: float
    spread_s: float
    chi2_per_dof: float
    fits: int
    left_out: int


class LagPool:
    """The accepted fits of a recording and their pooled lag."""

    def __init__(self, outlier_sigmas: float = 5.0) -> None:
        self.outlier_sigmas = outlier_sigmas
        self._lags: list[float] = []
        self._stds: list[float] = []
        self.refused = 0

    def add(self, fit: LagFit) -> None:
        if fit.ok and math.isfinite(fit.lag_s) and fit.std_s > 0:
            self._lags.append(fit.lag_s)
            self._stds.append(fit.std_s)
        else:
            self.refused += 1

    @property
    def accepted(self) -> int:
        return len(self._lags)

    def estimate(self, last: int | None = None) -> PooledLag | None:
        """The pooled lag (of the ``last`` accepted fits; None: of all),
        None before any fit was accepted."""
        if not self._lags:
            return None
        x = np.array(self._lags[-last:] if last else self._lags)
        s = np.array(self._stds[-last:] if last else self._stds)
        # Far outside: against the median and the fits' robust spread (a
        # stray fit must not widen the yardstick it is measured with).
        centre = float(np.median(x))
        mad = 1.4826 * float(np.median(np.abs(x - centre)))
        spread2 = max(0.0, mad * mad - float(np.median(s * s))) if len(x) > 2 else 0.0
        keep = np.abs(x - centre) <= self.outlier_sigmas * np.sqrt(s * s + spread2)
        if keep.sum() < max(1, (len(x) + 1) // 2):  # no majority agrees: keep all
            keep[:] = True
        pooled = _random_effects(x[keep], s[keep])
        mean, se, spread, chi2 = pooled
        return PooledLag(
            lag_s=mean,
            std_s=math.hypot(se, spread),
            standard_error_s=se,
            spread_s=spread,
            chi2_per_dof=chi2,
            fits=int(keep.sum()),
            left_out=int((~keep).sum()),
        )


def _random_effects(x: np.ndarray, s: np.ndarray) -> tuple[float, float, float, float]:
    """(mean, its standard error, between-fit spread, chi2 per degree of
    freedom) of values ``x`` with standard errors ``s`` (DerSimonian-Laird)."""
    w = 1.0 / (s * s)
    mean = float((w * x).sum() / w.sum())
    n = len(x)
    if n < 2:  # its own error, exactly (not 1 / sqrt(1 / s^2) rounded)
        return float(x[0]), float(s[0]), 0.0, math.nan
    q = float((w * (x - mean) ** 2).sum())
    c = float(w.sum() - (w * w).sum() / w.sum())
    tau2 = max(0.0, (q - (n - 1)) / c) if c > 0 else 0.0
    ws = 1.0 / (s * s + tau2)
    mean = float((ws * x).sum() / ws.sum())
    return mean, float(1.0 / math.sqrt(ws.sum())), math.sqrt(tau2), q / (n - 1)
