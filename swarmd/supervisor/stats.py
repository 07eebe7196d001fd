"""Binomial confidence intervals for success rates."""

from __future__ import annotations

import math

from scipy.stats import norm


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (no continuity correction) for `successes` out of `trials`.

    With p = k/n and z the two-sided normal quantile:
        centre = (p + z^2 / 2n) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)
    For n = 0 nothing is known: (0, 1).
    """
    if isinstance(successes, bool) or isinstance(trials, bool):
        raise ValueError("successes and trials must be integers")
    k, n = int(successes), int(trials)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= successes <= trials, got {k} of {n}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n == 0:
        return 0.0, 1.0
    z = float(norm.ppf(0.5 + confidence / 2))
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def mean_interval(values, confidence: float = 0.95) -> tuple[float | None, float, float]:
    """(mean, low, high): Student t interval of the mean of per-trial scores in [0, 1] (clipped to
    [0, 1]); (None, 0, 1) for no values, a zero-width interval for one."""
    from scipy.stats import t as student_t

    v = [float(x) for x in values]
    n = len(v)
    if n == 0:
        return None, 0.0, 1.0
    m = sum(v) / n
    if n == 1:
        return m, m, m
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1))
    half = float(student_t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return m, max(0.0, m - half), min(1.0, m + half)


def difference_interval(k1: int, n1: int, k2: int, n2: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """(p1 - p2, low, high): Newcombe's hybrid score interval for a difference of two independent
    proportions (method 10 of Newcombe 1998), built from the two Wilson intervals."""
    if n1 == 0 or n2 == 0:
        return 0.0, -1.0, 1.0
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1, confidence)
    l2, u2 = wilson_interval(k2, n2, confidence)
    d = p1 - p2
    low = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    high = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return d, max(-1.0, low), min(1.0, high)


def fisher_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test that two success proportions are equal."""
    from scipy.stats import fisher_exact

    if n1 == 0 or n2 == 0:
        return 1.0
    return float(fisher_exact([[k1, n1 - k1], [k2, n2 - k2]], alternative="two-sided")[1])


def welch(values1, values2, confidence: float = 0.95) -> tuple[float | None, float, float, float]:
    """(mean1 - mean2, low, high, p): Welch's t test and interval for the difference of two means."""
    from scipy.stats import ttest_ind

    import warnings

    a, b = [float(x) for x in values1], [float(x) for x in values2]
    if len(a) < 2 or len(b) < 2:
        return None, -1.0, 1.0, 1.0
    with warnings.catch_warnings():  # identical samples: scipy warns, the answer is still defined
        warnings.simplefilter("ignore", RuntimeWarning)
        res = ttest_ind(a, b, equal_var=False)
        ci = res.confidence_interval(confidence)
    d = sum(a) / len(a) - sum(b) / len(b)
    p = float(res.pvalue) if math.isfinite(res.pvalue) else (1.0 if d == 0 else 0.0)
    low = float(ci.low) if math.isfinite(ci.low) else d
    high = float(ci.high) if math.isfinite(ci.high) else d
    return d, low, high, p
