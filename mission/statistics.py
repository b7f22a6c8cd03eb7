"""Statistics over seeds, one definition for `compare`, `repro` and `report`. Pure.

mean_ci: mean, the sample standard deviation s (ddof = 1) and the 95 % confidence interval of the mean,
mean +- t(0.975, n - 1) s / sqrt(n) (Student t); non-finite values are left out; n = 1 gives no std or
interval (nan). Paired reduction of c against a baseline b, per seed: r = 100 (b - c) / b (nan where b = 0);
reduction_pct is the same of two means. win_shares: the fraction of seeds on which each controller is lowest,
exact ties split equally (the shares of an axis sum to 1).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats


def mean_ci(values, level: float = 0.95) -> dict:
    """{'mean', 'std' (ddof 1), 'ci95': [lo, hi], 'n'} of the mean by Student's t; nan where undefined."""
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    n = v.size
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "ci95": [math.nan, math.nan], "n": 0}
    mean = float(v.mean())
    if n == 1:
        return {"mean": mean, "std": math.nan, "ci95": [math.nan, math.nan], "n": 1}
    std = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": n}


def paired_reduction_pct(base, new) -> np.ndarray:
    """Per seed 100 (base - new) / base; nan where base is 0."""
    b, c = np.asarray(base, float), np.asarray(new, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0.0, 100.0 * (b - c) / b, np.nan)


def reduction_pct(base: float, new: float) -> float:
    """100 (base - new) / base of two numbers (the paper's 'Reduction (%)' of the means); nan for base 0."""
    return 100.0 * (base - new) / base if base else math.nan


def win_shares(iae_by_ctrl: dict) -> dict:
    """{ctrl: share of seeds with the lowest value}, ties split equally; iae_by_ctrl: {ctrl: per-seed array}."""
    names = list(iae_by_ctrl)
    m = np.column_stack([np.asarray(iae_by_ctrl[c], float) for c in names])      # seeds x controllers
    if m.shape[0] == 0:
        return {c: math.nan for c in names}
    best = m == m.min(axis=1, keepdims=True)
    credit = best / best.sum(axis=1, keepdims=True)
    return {c: float(credit[:, i].mean()) for i, c in enumerate(names)}


__all__ = ["mean_ci", "paired_reduction_pct", "reduction_pct", "win_shares"]
