"""The learner's statistics: the explicit evidence behind each structural choice.

Everything here is deterministic (no random draws) and cheap: the learner calls these
functions once per operator, mode pair or rule, never per step of a large dataset.

* :func:`fit_failure_prior`: an empirical-Bayes Beta prior on an operator's failure
  probability, fitted to every operator's (attempts, failures) by maximum marginal
  likelihood (beta-binomial) over a fixed grid. Operators seen rarely borrow strength from
  the others; an operator with many attempts keeps its own rate.
* :func:`beta_interval`: an equal-tailed credible interval of a Beta posterior, by numerical
  integration on a fixed grid.
* :func:`split_test`: the likelihood-ratio test that decides whether a rare effect is a mode
  of its own or a misperceived instance of a more frequent one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# chi-square(1) quantile at 95%: a split (one more free parameter) must improve twice the
# log-likelihood by at least this much
CHI2_1_95 = 3.841459
# the Beta prior's mean and strength are searched on these grids
_MEANS = tuple(np.round(np.concatenate([np.arange(0.005, 0.05, 0.005), np.arange(0.05, 0.51, 0.01)]), 6))
_STRENGTHS = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0, 128.0, 256.0)
# the prior used when no operator has data: Jeffreys, Beta(1/2, 1/2)
JEFFREYS = (0.5, 0.5)
# weights of the shared part searched
_WEIGHTS = (0.8, 0.9, 0.95, 1.0)


@dataclass(frozen=True)
class BetaPrior:
    """A two-part prior on an operator's failure probability: with weight ``w`` the skill is
    like the others (Beta(a, b), fitted to all operators), otherwise it is its own
    (Jeffreys' Beta(1/2, 1/2)). Each operator's data decide, through their marginal
    likelihood under each part, how much it borrows from the others: a rarely tried skill
    borrows much, a skill that clearly fails more often than the rest keeps its own rate.

    ``components``, when given, are ``(weight, a, b, w)``: the grid points of the
    hyperparameters with their posterior weights given every operator's data (a uniform
    hyperprior over the grid). The posterior mean is then averaged over them, so a
    heterogeneity the data cannot rule out is not ruled out by picking one point
    (``a``, ``b``, ``w`` are the most likely point, for the report's intervals)."""

    a: float  # pseudo-failures of the shared part
    b: float  # pseudo-successes of the shared part
    how: str  # how it was chosen, for the report
    w: float = 1.0  # weight of the shared part
    components: tuple[tuple[float, float, float, float], ...] = ()

    @property
    def mean(self) -> float:
        if self.components:
            return sum(p * a / (a + b) for p, a, b, _ in self.components)
        return self.a / (self.a + self.b)

    def posterior_failure(self, n: int, f: int) -> float:
        """Posterior mean failure probability after ``f`` failures in ``n`` attempts."""
        if self.components:
            return sum(p * _two_part_mean(a, b, w, n, f) for p, a, b, w in self.components)
        return _two_part_mean(self.a, self.b, self.w, n, f)

    def to_json(self) -> dict:
        out = {"a": round(self.a, 6), "b": round(self.b, 6), "mean": round(self.mean, 6),
               "strength": round(self.a + self.b, 6), "shared_weight": self.w,
               "how": self.how}
        if self.components:
            out["grid_points_averaged"] = len(self.components)
            out["expected_strength"] = round(sum(p * (a + b) for p, a, b, _ in self.components), 3)
            out["expected_shared_weight"] = round(sum(p * w for p, _, _, w in self.components), 4)
        return out


def _two_part_mean(a: float, b: float, w: float, n: int, f: int) -> float:
    shared = (f + a) / (n + a + b)
    if w >= 1.0:
        return shared
    own = (f + JEFFREYS[0]) / (n + sum(JEFFREYS))
    l1 = _log_beta(f + a, n - f + b) - _log_beta(a, b)
    l2 = _log_beta(f + JEFFREYS[0], n - f + JEFFREYS[1]) - _log_beta(*JEFFREYS)
    top = max(l1, l2)
    p1 = w * math.exp(l1 - top)
    p2 = (1 - w) * math.exp(l2 - top)
    return (p1 * shared + p2 * own) / (p1 + p2)


def _log_beta(a: float, b: float) -> float:
    return math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)


def fit_failure_prior(counts: list[tuple[int, int]]) -> BetaPrior:
    """Beta prior on failure probability from ``(attempts, failures)`` per operator.

    The marginal likelihood of the two-part beta-binomial model at every point of the grids
    above (mean, strength, shared weight) gives, with a uniform hyperprior over the grid,
    the posterior weight of each point; :meth:`BetaPrior.posterior_failure` averages over
    them (points below 1e-9 of the largest weight are dropped). The most likely point (ties
    to the simpler, then the weaker prior) is reported as ``a``, ``b``, ``w``. A single
    most likely point is not used alone: with 16 skills that rarely fail and one that often
    does, it is often the strongest prior on the grid (Beta(10, 246) on one seed), which
    pulls the outlier's 2 failures in 9 down to 0.05. With fewer than two operators that
    have attempts, Jeffreys' prior."""
    data = [(n, f) for n, f in counts if n > 0]
    if len(data) < 2:
        return BetaPrior(*JEFFREYS, how="Jeffreys (fewer than two operators with attempts)")
    own = [_log_beta(f + JEFFREYS[0], n - f + JEFFREYS[1]) - _log_beta(*JEFFREYS)
           for n, f in data]
    best = None
    points: list[tuple[float, float, float, float]] = []  # (log-likelihood, a, b, w)
    for k in _STRENGTHS:
        for m in _MEANS:
            a, b = float(m) * k, (1 - float(m)) * k
            shared = [_log_beta(f + a, n - f + b) - _log_beta(a, b) for n, f in data]
            for w in _WEIGHTS:
                if w == 1.0:
                    ll = sum(shared)
                else:
                    ll = 0.0
                    for l1, l2 in zip(shared, own, strict=True):
                        top = max(l1, l2)
                        ll += top + math.log(w * math.exp(l1 - top) + (1 - w) * math.exp(l2 - top))
                points.append((ll, a, b, w))
                # ties: the simpler prior (no second part), then the weaker one
                key = (round(ll, 9), w, -k)
                if best is None or key > best[0]:
                    best = (key, a, b, w)
    _, a, b, w = best
    top = max(p[0] for p in points)
    kept = [(math.exp(ll - top), pa, pb, pw) for ll, pa, pb, pw in points
            if ll - top > math.log(1e-9)]
    total = math.fsum(x[0] for x in kept)
    components = tuple((x / total, pa, pb, pw) for x, pa, pb, pw in kept)
    return BetaPrior(a, b, w=w, components=components,
                     how=f"hierarchical Bayes over {len(data)} operators (two-part "
                     "beta-binomial: shared Beta(a, b) with weight w, Jeffreys otherwise; "
                     "posterior means averaged over the grid of (mean, strength, w) under a "
                     "uniform hyperprior; a, b, w: the most likely point)")


def beta_interval(a: float, b: float, level: float = 0.9) -> tuple[float, float]:
    """Equal-tailed credible interval of Beta(a, b) (a, b > 0), to about 1e-3."""
    grid = (np.arange(4000) + 0.5) / 4000
    logpdf = (a - 1) * np.log(grid) + (b - 1) * np.log1p(-grid)
    pdf = np.exp(logpdf - logpdf.max())
    cdf = np.cumsum(pdf)
    cdf /= cdf[-1]
    lo = float(grid[np.searchsorted(cdf, (1 - level) / 2)])
    hi = float(grid[min(np.searchsorted(cdf, 1 - (1 - level) / 2), len(grid) - 1)])
    return round(lo, 3), round(hi, 3)


def multinomial_ll(counts: list[int]) -> float:
    """Maximized log-likelihood of category counts (0 log 0 = 0)."""
    total = sum(counts)
    return sum(c * math.log(c / total) for c in counts if c)


@dataclass(frozen=True)
class SplitTest:
    """Separate modes (split) versus one mode with misread facts (merge)."""

    ll_split: float
    ll_merge: float
    statistic: float  # 2 (ll_split - ll_merge)
    split: bool
    # significant, but no step of the rarer mode shows its difference by a reliable reading
    unsupported: bool = False

    def describe(self) -> str:
        if self.unsupported:
            return (f"likelihood-ratio 2*dLL = {self.statistic:.2f}, but no reliable reading "
                    "shows the merged steps' difference (only passive readings of a "
                    "sometimes-misread predicate): merged into the mode whose re-priced "
                    "readings are likelier")
        verdict = "kept apart" if self.split else "merged"
        return (f"likelihood-ratio 2*dLL = {self.statistic:.2f} "
                f"({'>' if self.split else '<='} {CHI2_1_95:.2f}, chi-square(1) at 95%): {verdict}")


def split_test(n_rare: int, n_common: int, n_total: int, reading_cost: float) -> SplitTest:
    """Is a rare effect (``n_rare`` steps) a mode of its own beside a common one?

    Split: the two modes with their own frequencies, the readings as reconstructed. Merge:
    one mode with the pooled frequency; the rare steps' facts then take the common mode's
    values, and ``reading_cost`` (<= 0) is the log-likelihood the readings lose by it (the
    readings that become misreadings, priced by the predicate's misreading rate). The split
    is kept only when the likelihood-ratio statistic exceeds the chi-square(1) 95% quantile;
    otherwise the simpler model wins."""
    rest = n_total - n_rare - n_common
    ll_split = multinomial_ll([n_rare, n_common, rest])
    ll_merge = multinomial_ll([n_rare + n_common, rest]) + reading_cost
    stat = 2.0 * (ll_split - ll_merge)
    return SplitTest(ll_split, ll_merge, stat, stat > CHI2_1_95)


class MisreadRates:
    """P(reading != truth | predicate, truth), smoothed, from readings compared with the
    reconstructed states: the price of declaring a reading a misreading."""

    def __init__(self, conditions: dict | None = None):
        # predicate -> (condition predicate, positions): rates are also kept per value
        self.conditions = dict(conditions or {})
        self.wrong: dict[tuple, int] = {}
        self.total: dict[tuple, int] = {}

    def add(self, pred: str, truth: bool, wrong: int, total: int, cond=None) -> None:
        key = (pred, truth, cond)
        self.wrong[key] = self.wrong.get(key, 0) + wrong
        self.total[key] = self.total.get(key, 0) + total
        self._overall = None
        self._table = None

    def rate(self, pred: str, truth: bool, cond=None) -> float:
        """The rate shrunk towards the overall misreading rate of every reading (two
        pseudo-readings of it; itself Laplace-smoothed), so a truth value never read keeps
        the perceiver's usual accuracy instead of an uninformative 1/2; for a condition
        value without readings, the predicate's pooled rate."""
        key = (pred, truth, cond)
        if cond is not None and not self.total.get(key):
            key = (pred, truth, None)
        base = self.overall()
        return (self.wrong.get(key, 0) + 2 * base) / (self.total.get(key, 0) + 2)

    def overall(self) -> float:
        cached = getattr(self, "_overall", None)
        if cached is not None:
            return cached
        plain = [k for k in self.total if k[2] is None]
        w = sum(self.wrong.get(k, 0) for k in plain)
        n = sum(self.total[k] for k in plain)
        self._overall = (w + 1) / (n + 2)
        return self._overall

    def table(self) -> dict:
        """predicate -> ((P(1|false), P(0|true)), {cond: (P(1|false), P(0|true))}), cached."""
        cache = getattr(self, "_table", None)
        if cache is None:
            cache = self._table = _RateTable(self)
        return cache

    def log_p(self, pred: str, truth: bool, reading: int, cond=None) -> float:
        """log P(reading | truth) for a known reading (0 or 1)."""
        r = self.rate(pred, truth, cond)
        return math.log(r if bool(reading) != truth else 1.0 - r)


_KAPPAS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 1024.0)


def fit_dirichlet_strength(counts: list[list[int]]) -> tuple[float, list[float]]:
    """Pooled distribution and prior strength for a group of count vectors.

    The centre is the pooled frequency; the strength maximizes the Dirichlet-multinomial
    marginal likelihood of the group's vectors over a fixed grid (ties to the weaker prior;
    0 means the vectors keep their own frequencies). A single vector is not pooled."""
    from math import lgamma

    total = [sum(col) for col in zip(*counts, strict=True)]
    grand = sum(total)
    if len(counts) < 2 or not grand:
        return 0.0, [t / grand if grand else 0.0 for t in total]
    center = [t / grand for t in total]
    best = None
    for kappa in _KAPPAS:
        if kappa == 0.0:
            # no pooling: each vector under its own uniform Dirichlet prior over the
            # categories the group uses (a marginal likelihood too, so the comparison is fair)
            used = [m > 0 for m in center]
            k = sum(used)
            ll = 0.0
            for c in counts:
                n = sum(x for x, u in zip(c, used, strict=True) if u)
                ll += lgamma(k) - lgamma(n + k) + sum(
                    lgamma(x + 1) for x, u in zip(c, used, strict=True) if u)
        else:
            ll = 0.0
            for c in counts:
                n = sum(c)
                ll += lgamma(kappa) - lgamma(n + kappa)
                for x, m in zip(c, center, strict=True):
                    if m > 0:
                        ll += lgamma(x + kappa * m) - lgamma(kappa * m)
        key = (round(ll, 9), -kappa)
        if best is None or key > best[0]:
            best = (key, kappa)
    return best[1], center


class _RateTable(dict):
    def __init__(self, rates: MisreadRates):
        super().__init__()
        self.rates = rates

    def __missing__(self, pred):
        r = self.rates
        value = (
            (r.rate(pred, False), r.rate(pred, True)),
            {c: (r.rate(pred, False, c), r.rate(pred, True, c)) for c in (False, True)},
        )
        self[pred] = value
        return value


def rounded_probabilities(counts: list[int]) -> list[float]:
    """Empirical frequencies with six decimals that sum to exactly 1."""
    total = sum(counts)
    if total == 0:
        return [round(1.0 / len(counts), 6)] * len(counts) if counts else []
    probs = [round(c / total, 6) for c in counts]
    drift = round(1.0 - sum(probs), 6)
    if drift:
        i = max(range(len(probs)), key=lambda k: probs[k])
        probs[i] = round(probs[i] + drift, 6)
    return probs
