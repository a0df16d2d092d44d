"""Linear mixed model by profiled (RE)ML deviance, as lme4 fits it (Bates, Mächler, Bolker & Walker 2015).

y = X beta + Z b + e, b = Lambda(theta) u, u ~ N(0, sigma² I), e ~ N(0, sigma² I). For a given theta the penalised
least squares problem is solved through the Cholesky factor L of Lambda' Z'Z Lambda + I (dense: q random effects,
a few hundred at most in a rating study) and the Cholesky factor RX of X' V^-1 X, V = I + Z Lambda Lambda' Z';
beta and sigma are profiled out:

    ML:   d(theta) = log|L|² + n (1 + log(2 pi r² / n))
    REML: d(theta) = log|L|² + log|RX|² + (n - p) (1 + log(2 pi r² / (n - p)))

with r² the penalised residual sum of squares. The deviance and its exact gradient in theta (traces of the
q x q matrices Z'V^-1 Z and Z'V^-1 X (X'V^-1 X)^-1 X'V^-1 Z) come from the cross products Z'Z, Z'X, X'X, Z'y, X'y
and y'y computed once, so an evaluation costs O(q³) whatever the number of rows. theta (the lower-triangular
relative covariance factor of each random term, column by column, as lme4's getME(m, "theta")) is optimised by
L-BFGS-B from theta = 1 (diagonal) / 0 (off-diagonal), diagonal elements bounded below by 0. A fit whose theta
has a diagonal element below 1e-4 is singular, as lme4's isSingular() says.

The tests of the fixed effects use Satterthwaite df (satterthwaite.py, lmerTest's default) or, with
`ddf="kenward-roger"`, Kenward-Roger's (kenward_roger.py; REML fits only, as lmerTest).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import linalg, optimize, stats

from morphlab.analysis.mixed import design as ds
from morphlab.analysis.mixed.kenward_roger import KenwardRoger, require_reml
from morphlab.analysis.mixed.satterthwaite import Satterthwaite, fixed_table, type3_table
from morphlab.errors import InputError

SINGULAR_TOL = 1e-4  # lme4's isSingular() tolerance on theta
SINGULAR_MESSAGE = "boundary (singular) fit: see help('isSingular')"
DDF = ("satterthwaite", "kenward-roger")  # denominator df methods (lmerTest's ddf, emmeans' lmer.df)


class MixedModelWarning(UserWarning):
    """A mixed model fit that needs attention (singular, not converged); the same text is in `result.warnings`."""


@dataclass
class RandomStructure:
    """Z (dense, n x q) and the map from theta to Lambda (q x q, block diagonal)."""

    Z: np.ndarray
    terms: tuple  # (RandomTerm, group levels, column names) per term, in lme4's order
    rows: np.ndarray  # Lambda[rows, cols] = theta[index]
    cols: np.ndarray
    index: np.ndarray
    lower: np.ndarray  # lower bound of each theta (0 on diagonals)
    start: np.ndarray
    block_sizes: tuple  # p_k of each term


def random_structure(frame: pd.DataFrame, terms: Sequence[ds.RandomTerm], factors: ds.Factors) -> RandomStructure:
    """Z and Lambda's pattern; terms ordered by decreasing number of levels as lme4's mkReTrms does."""
    parts = []
    for term in terms:
        g, levels = ds.group_codes(frame, term.group)
        mat, names, _ = ds.model_matrix(term.effects, term.intercept, factors, n=len(frame))
        parts.append((term, g, levels, mat, names))
    nlev = [len(p[2]) for p in parts]
    if any(np.diff(nlev) > 0):
        order = np.argsort(nlev, kind="stable")[::-1]
        parts = [parts[i] for i in order]
    n = len(frame)
    blocks, rows, cols, index, lower, start, out_terms, sizes = [], [], [], [], [], [], [], []
    offset = 0
    t = 0
    for term, g, levels, mat, names in parts:
        p, m = mat.shape[1], len(levels)
        if m >= n:
            raise InputError(
                "random",
                f"({' + '.join(names)} | {term.group_name})",
                f"expected fewer levels of {term.group_name!r} than observations, found {m} levels for {n} rows",
            )
        z = np.zeros((n, m * p))
        z[np.arange(n)[:, None], g[:, None] * p + np.arange(p)] = mat
        blocks.append(z)
        ti, tj = np.tril_indices(p)
        order = np.lexsort((ti, tj))  # column-major lower triangle, as lme4's theta
        ti, tj = ti[order], tj[order]
        base = offset + np.arange(m)[:, None] * p
        rows.append((base + ti).ravel())
        cols.append((base + tj).ravel())
        index.append(np.tile(t + np.arange(ti.size), m))
        lower += [0.0 if i == j else -np.inf for i, j in zip(ti, tj, strict=True)]
        start += [1.0 if i == j else 0.0 for i, j in zip(ti, tj, strict=True)]
        out_terms.append((term, levels, names))
        sizes.append(p)
        offset += m * p
        t += ti.size
    return RandomStructure(
        np.hstack(blocks),
        tuple(out_terms),
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(index),
        np.array(lower),
        np.array(start),
        tuple(sizes),
    )


class ProfiledDeviance:
    """The profiled deviance of one model and its pieces at a theta (arrays only, no data frames)."""

    def __init__(self, X: np.ndarray, y: np.ndarray, re: RandomStructure, reml: bool):
        self.n, self.p = X.shape
        self.q = re.Z.shape[1]
        self.re, self.reml = re, reml
        Z = re.Z
        self.ZtZ, self.ZtX, self.Zty = Z.T @ Z, Z.T @ X, Z.T @ y
        self.XtX, self.Xty, self.yty = X.T @ X, X.T @ y, float(y @ y)
        self.ntheta = re.lower.size
        self.dof = self.n - self.p if reml else self.n
        self.diagonal = all(k == 1 for k in re.block_sizes)  # random intercepts only: Lambda is diagonal

    def lt(self, lam, A):
        """Lambda' A (elementwise when Lambda is diagonal)."""
        return np.diag(lam)[:, None] * A if self.diagonal else lam.T @ A

    def rmul(self, A, lam):
        """A Lambda."""
        return A * np.diag(lam)[None, :] if self.diagonal else A @ lam

    def lam(self, theta: np.ndarray) -> np.ndarray:
        out = np.zeros((self.q, self.q))
        out[self.re.rows, self.re.cols] = theta[self.re.index]
        return out

    def solve(self, theta: np.ndarray) -> dict:
        """PLS solution at theta: beta, r², log-determinants and the factors."""
        lam = self.lam(theta)
        m = self.rmul(self.lt(lam, self.ZtZ), lam)
        m[np.diag_indices_from(m)] += 1.0
        chol = linalg.cholesky(m, lower=True)
        rzx = linalg.solve_triangular(chol, self.lt(lam, self.ZtX), lower=True)
        cu = linalg.solve_triangular(chol, self.lt(lam, self.Zty[:, None])[:, 0], lower=True)
        xvx = self.XtX - rzx.T @ rzx
        xvy = self.Xty - rzx.T @ cu
        rx = linalg.cholesky(xvx, lower=True)
        beta = linalg.cho_solve((rx, True), xvy)
        r2 = self.yty - cu @ cu - beta @ xvy
        return {
            "theta": theta,
            "lam": lam,
            "chol": chol,
            "rx": rx,
            "beta": beta,
            "r2": max(r2, 1e-300),
            "ldL2": 2.0 * np.log(np.diag(chol)).sum(),
            "ldRX2": 2.0 * np.log(np.diag(rx)).sum(),
        }

    def deviance(self, s: dict) -> float:
        d = s["ldL2"] + self.dof * (1.0 + np.log(2.0 * np.pi * s["r2"] / self.dof))
        return d + s["ldRX2"] if self.reml else d

    def _traces(self, s: dict):
        """S, Z'V^-1 X and w: d dev / d theta_t = 2 sum over Lambda's entries t of S Lambda - c w (Lambda'w)'."""
        lam, chol = s["lam"], s["chol"]
        k = self.rmul(self.ZtZ, lam)
        half = linalg.solve_triangular(chol, k.T, lower=True)  # L^-1 Lambda' Z'Z
        P = self.ZtZ - half.T @ half
        B = self.ZtX - half.T @ linalg.solve_triangular(chol, self.lt(lam, self.ZtX), lower=True)
        ze = self.Zty - self.ZtX @ s["beta"]
        w = ze - half.T @ linalg.solve_triangular(chol, self.lt(lam, ze[:, None])[:, 0], lower=True)
        if self.reml:
            C = linalg.cho_solve((s["rx"], True), np.eye(self.p))
            P = P - B @ C @ B.T
        return P, B, w

    def _pattern_sum(self, G: np.ndarray) -> np.ndarray:
        re = self.re
        return 2.0 * np.bincount(re.index, weights=G[re.rows, re.cols], minlength=self.ntheta)

    def fun_grad(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        s = self.solve(theta)
        S, _, w = self._traces(s)
        lam = s["lam"]
        G = self.rmul(S, lam) - (self.dof / s["r2"]) * np.outer(w, lam.T @ w)
        return self.deviance(s), self._pattern_sum(G)

    # --- the (theta, sigma) parameterisation of lmerTest (deviance not profiled over sigma) ---

    def varpar_grad(self, varpar: np.ndarray) -> np.ndarray:
        """Gradient of lmerTest's devfun_vp: ML or REML deviance at (theta, sigma), beta at its optimum."""
        theta, sigma = varpar[:-1], varpar[-1]
        s = self.solve(theta)
        S, _, w = self._traces(s)
        lam = s["lam"]
        gt = self._pattern_sum(self.rmul(S, lam) - np.outer(w, lam.T @ w) / sigma**2)
        gs = -2.0 * s["r2"] / sigma**3 + 2.0 * self.dof / sigma
        return np.append(gt, gs)

    def covbeta_jacobian(self, varpar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cov(beta) = sigma² (X'V^-1 X)^-1 at (theta, sigma) and its derivatives (n_varpar, p, p), exact."""
        theta, sigma = varpar[:-1], varpar[-1]
        s = self.solve(theta)
        lam = s["lam"]
        C = linalg.cho_solve((s["rx"], True), np.eye(self.p))
        B = self._b(s)
        LB = lam.T @ B
        re = self.re
        jac = np.zeros((self.ntheta + 1, self.p, self.p))
        for t in range(self.ntheta):
            sel = re.index == t
            half = B[re.rows[sel]].T @ LB[re.cols[sel]]  # B' dLambda Lambda' B
            btgb = half + half.T
            jac[t] = sigma**2 * C @ btgb @ C
        jac[-1] = 2.0 * sigma * C
        return sigma**2 * C, jac

    def _b(self, s: dict) -> np.ndarray:
        """Z'V^-1 X (q x p)."""
        lam = s["lam"]
        kminv = linalg.cho_solve((s["chol"], True), lam.T @ self.ZtZ).T
        return self.ZtX - kminv @ (lam.T @ self.ZtX)


def optimise(dev: ProfiledDeviance) -> tuple[np.ndarray, list[str]]:
    """theta minimising the deviance, and warnings when the optimiser did not converge."""
    re = dev.re
    bounds = [(lo if np.isfinite(lo) else None, None) for lo in re.lower]
    start = re.start
    for _ in range(4):
        res = optimize.minimize(
            dev.fun_grad,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-15, "gtol": 1e-9, "maxiter": 2000, "maxcor": 20},
        )
        theta = np.where(re.lower == 0, np.maximum(res.x, 0.0), res.x)
        # the deviance is even in a random intercept's theta, so theta = 0 is always stationary: leave it
        # unless it is a minimum along each such axis (probe small steps inwards)
        better = _escape_boundary(dev, theta, res.fun)
        if better is None:
            break
        start = better
    notes = []
    _, grad = dev.fun_grad(theta)
    free = ~((re.lower == 0) & (theta <= 0) & (grad > 0))  # a gradient pushing into the bound is fine
    if not res.success and np.abs(grad[free]).max(initial=0.0) > 1e-3:
        notes.append(f"Model failed to converge: {res.message} (max|grad| = {np.abs(grad[free]).max():.3g})")
    return theta, notes


def _escape_boundary(dev: ProfiledDeviance, theta: np.ndarray, value: float) -> np.ndarray | None:
    """A better start than theta when moving a zero diagonal theta inwards lowers the deviance, else None."""
    for i in np.flatnonzero((dev.re.lower == 0) & (theta <= 0)):
        for step in (1e-3, 1e-2, 1e-1):
            trial = theta.copy()
            trial[i] = step
            if dev.deviance(dev.solve(trial)) < value - 1e-10:
                return trial
    return None


def variance_table(re: RandomStructure, theta: np.ndarray, sigma: float) -> pd.DataFrame:
    """Variance components as lme4's as.data.frame(VarCorr(m)): grp, var1, var2, vcov, sdcor."""
    rows = []
    t = 0
    seen: dict[str, int] = {}
    for (term, _, names), p in zip(re.terms, re.block_sizes, strict=True):
        k = p * (p + 1) // 2
        T = np.zeros((p, p))
        ti, tj = np.tril_indices(p)
        order = np.lexsort((ti, tj))
        T[ti[order], tj[order]] = theta[t : t + k]
        t += k
        cov = sigma**2 * T @ T.T
        sd = np.sqrt(np.diag(cov))
        grp = term.group_name
        seen[grp] = seen.get(grp, -1) + 1
        label = grp if seen[grp] == 0 else f"{grp}.{seen[grp]}"
        for i in range(p):
            rows.append((label, names[i], None, cov[i, i], sd[i]))
        for j in range(p):
            for i in range(j + 1, p):
                corr = cov[i, j] / (sd[i] * sd[j]) if sd[i] > 0 and sd[j] > 0 else np.nan
                rows.append((label, names[j], names[i], cov[i, j], corr))
    rows.append(("Residual", None, None, sigma**2, sigma))
    return pd.DataFrame(rows, columns=["group", "var1", "var2", "variance", "sd_or_corr"])


@dataclass(frozen=True)
class LmmResult:
    """A fitted linear mixed model (see `lmm`).

    Attributes
    ----------
    fixed : DataFrame
        term, estimate, se, df, t, p: lmerTest's summary(m, ddf = ) table (Kenward-Roger: SEs from the adjusted
        covariance).
    anova : DataFrame
        effect, sum_sq, mean_sq, num_df, den_df, F, p: type III F tests (lmerTest's anova(m, ddf = )).
    variance : DataFrame
        group, var1, var2, variance, sd_or_corr: lme4's as.data.frame(VarCorr()) (var2 set on covariance rows,
        whose sd_or_corr is the correlation).
    loglik, reml, sigma, n_obs, n_groups, singular, converged, warnings, contrasts, formula
    ddf : str
        "satterthwaite" or "kenward-roger": the denominator df of `fixed` and `anova`, and `emmeans`' default.
    """

    fixed: pd.DataFrame
    anova: pd.DataFrame
    variance: pd.DataFrame
    loglik: float
    reml: bool
    sigma: float
    n_obs: int
    n_groups: dict
    singular: bool
    warnings: tuple[str, ...]
    contrasts: str
    formula: str
    dropped_rows: int
    model: FittedLmm = field(repr=False)  # the fitted internals, for emmeans()
    ddf: str = "satterthwaite"

    @property
    def deviance(self) -> float:
        """-2 log-likelihood (lme4 prints this as 'REMLcrit' for a REML fit)."""
        return -2.0 * self.loglik

    @property
    def aic(self) -> float:
        k = self.model.beta.size + self.model.theta.size + 1
        return self.deviance + 2 * k

    def __repr__(self) -> str:
        kind = "REML" if self.reml else "ML"
        flags = " [singular]" if self.singular else ""
        return f"LmmResult({self.formula}, {kind}, logLik {self.loglik:.2f}, {self.n_obs} obs{flags})"


def ddf_method(value, function: str, argument: str) -> str:
    """The denominator df method `value` names (one of DDF, any letter case), else InputError."""
    if not isinstance(value, str) or value.lower() not in DDF:
        raise InputError(function, argument, f"expected one of {', '.join(map(repr, DDF))}, found {value!r}")
    return value.lower()


@dataclass
class FittedLmm:
    """What emmeans() and the df methods need: beta, its covariance and the variance-parameter pieces."""

    beta: np.ndarray
    vcov: np.ndarray
    theta: np.ndarray
    sigma: float
    columns: list
    assign: np.ndarray
    fixed_terms: tuple
    factors: ds.Factors
    xtx: np.ndarray
    satterthwaite: Satterthwaite
    deviance: ProfiledDeviance | None = field(default=None, repr=False)  # for Kenward-Roger
    reml: bool = True
    _kenward_roger: KenwardRoger | None = field(default=None, init=False, repr=False)

    def tests(self, ddf: str, function: str = "lmm", argument: str = "ddf"):
        """Satterthwaite or Kenward-Roger (computed on first use) tests of this fit: `vcov`, `df(L)`,
        `f_test(L, beta)`. InputError naming `function` and `argument` for an unknown method, or
        Kenward-Roger on an ML fit."""
        method = ddf_method(ddf, function, argument)
        if method == "satterthwaite":
            return self.satterthwaite
        require_reml(self.reml, function, argument)
        if self._kenward_roger is None:
            self._kenward_roger = KenwardRoger(self.deviance, self.theta, self.sigma)
        return self._kenward_roger


def lmm(
    data: pd.DataFrame,
    *,
    dv: str,
    fixed: str | Sequence[str],
    subject: str | None = None,
    stimulus: str | None = None,
    slopes: Sequence[str] = (),
    random: str | Sequence[str] | None = None,
    reml: bool = True,
    source: str = "data",
    ddf: str = "satterthwaite",
) -> LmmResult:
    """Linear mixed model with crossed random effects, as lme4's lmer() + lmerTest (sum-to-zero contrasts).

    Parameters
    ----------
    data : DataFrame
        Tidy data, one row per rating.
    dv : str
        Numeric dependent variable.
    fixed : str or sequence of str
        Fixed factor terms, e.g. ``"group * method"`` or ``["group", "method", "group:method"]``.
    subject, stimulus : str, optional
        Participant and stimulus columns; without `random` the random part is
        ``(1 + slopes | subject) + (1 | stimulus)`` (each where given).
    slopes : sequence of str
        Within-subject factors with a by-subject random slope (used with `subject`, not with `random`).
    random : str or sequence of str, optional
        The random part written as in lme4, e.g. ``"(1 + cond | participant) + (1 | stimulus)"``.
    reml : bool
        REML (default, as lmer) or maximum likelihood.
    source : str
        Name of the data in error messages.
    ddf : {"satterthwaite", "kenward-roger"}
        Denominator df of the t and F tests, as lmerTest's `ddf`: Satterthwaite (default) or Kenward-Roger
        (pbkrtest: adjusted covariance of the fixed effects, scaled F; REML fits only). Also the default of
        `emmeans` and `emm_contrasts`.

    Returns
    -------
    LmmResult
        Fixed effects with t tests, type III F tests, variance components, log-likelihood,
        singular-fit flag and warnings. `emmeans(result, ...)` gives marginal means and contrasts.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> rng = np.random.default_rng(1)
    >>> d = pd.DataFrame([(p, s, c) for p in range(12) for s in range(8) for c in "ab"],
    ...                  columns=["participant", "stimulus", "cond"])
    >>> d["rating"] = ((d.cond == "b") * 0.5 + rng.normal(0, 0.5, 12)[d.participant]
    ...                + rng.normal(0, 0.5, 8)[d.stimulus] + rng.normal(0, 1, len(d)))
    >>> fit = lmm(d, dv="rating", fixed="cond", subject="participant", stimulus="stimulus")
    >>> fit.anova[["effect", "num_df"]].to_dict("records"), fit.singular
    ([{'effect': 'cond', 'num_df': 1.0}], False)
    """
    method = ddf_method(ddf, "lmm", "ddf")
    if method == "kenward-roger":
        require_reml(reml, "lmm", "ddf")
    terms = ds.parse_fixed(fixed)
    rterms = _random_terms(random, subject, stimulus, slopes)
    cols = ds.model_columns(terms, rterms)
    frame, dropped = ds.prepare(data, dv, cols, source)
    if len(frame) == 0:
        raise InputError(source, f"column {dv!r}", "expected ratings, found no complete row")
    factor_names = tuple(
        dict.fromkeys([n for t in terms for n in t] + [n for r in rterms for t in r.effects for n in t])
    )
    factors = ds.factor_levels(frame, factor_names)
    ds.check_factors(factors, factor_names, source)
    ds.check_cells(frame, terms, factors, source)
    X, names, assign = ds.model_matrix(terms, True, factors, n=len(frame))
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise InputError(
            source, "fixed", "the fixed-effects design is rank deficient (a term is confounded with others)"
        )
    y = frame[dv].to_numpy(dtype=float)
    re = random_structure(frame, rterms, factors)
    dev = ProfiledDeviance(X, y, re, reml)
    theta, notes = optimise(dev)
    s = dev.solve(theta)
    sigma = float(np.sqrt(s["r2"] / dev.dof))
    loglik = -0.5 * dev.deviance(s)
    singular = bool(np.any(theta[re.lower == 0] < SINGULAR_TOL))
    if singular:
        notes.insert(0, SINGULAR_MESSAGE)
    satt = Satterthwaite(dev, theta, sigma)
    notes += satt.notes
    fitted = FittedLmm(s["beta"], satt.vcov_beta, theta, sigma, names, assign, terms, factors, dev.XtX, satt, dev, reml)
    tests = fitted.tests(method)
    formula = f"{dv} ~ {' + '.join(map(ds.term_label, terms)) or '1'} + " + " + ".join(
        f"({' + '.join((['1'] if r.intercept else ['0']) + [ds.term_label(t) for t in r.effects])} | {r.group_name})"
        for r in rterms
    )
    for note in notes:
        warnings.warn(f"{formula}: {note}", MixedModelWarning, stacklevel=2)
    return LmmResult(
        fixed=fixed_table(fitted, tests),
        anova=type3_table(fitted, tests),
        variance=variance_table(re, theta, sigma),
        loglik=float(loglik),
        reml=reml,
        sigma=sigma,
        n_obs=len(frame),
        n_groups={t.group_name: len(levels) for t, levels, _ in re.terms},
        singular=singular,
        warnings=tuple(notes),
        contrasts=ds.CONTRASTS,
        formula=formula,
        dropped_rows=dropped,
        model=fitted,
        ddf=method,
    )


def _random_terms(random, subject, stimulus, slopes) -> tuple[ds.RandomTerm, ...]:
    if random is not None:
        if slopes:
            raise InputError("slopes", None, "give slopes inside `random` when `random` is given")
        return ds.parse_random(random)
    if subject is None and stimulus is None:
        raise InputError("random", None, "expected `random`, or `subject` and/or `stimulus`, found none")
    if slopes and subject is None:
        raise InputError("slopes", None, "by-subject slopes need `subject`")
    parts = []
    if subject is not None:
        parts.append(f"(1{''.join(' + ' + s for s in slopes)} | {subject})")
    if stimulus is not None:
        parts.append(f"(1 | {stimulus})")
    return ds.parse_random(" + ".join(parts))


def t_test(estimate, se, df):
    """Two-sided t test p values (normal where df is infinite)."""
    t = np.asarray(estimate) / np.asarray(se)
    return t, 2.0 * stats.t.sf(np.abs(t), df)
