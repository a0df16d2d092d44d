"""Satterthwaite denominator degrees of freedom for linear combinations of the fixed effects, as lmerTest.

lmerTest (Kuznetsova, Brockhoff & Christensen 2017) works in the variance parameters varpar = (theta, sigma):
A = 2 H^+ is their asymptotic covariance (H the Hessian of the ML/REML deviance at (theta, sigma), inverted on its
eigenvalues above 1e-8), J_t = d cov(beta) / d varpar_t. For one contrast l, with v = l' cov(beta) l and
g_t = l' J_t l, df = 2 v² / (g' A g). For a q-row hypothesis L, L cov(beta) L' = P diag(d) P' gives q
independent t statistics along the rows of P'L with df nu_m; F = mean of their squares and its denominator df is
2E / (E - q), E = sum nu_m / (nu_m - 2) (2 when some nu_m <= 2; their mean when all are equal).

Here J is exact (cov(beta) = sigma² (X'V^-1 X)^-1 differentiated in closed form) and H is the Richardson
-extrapolated Jacobian of the exact gradient of the deviance (lmerTest: numDeriv's Hessian of the deviance), so
both agree with lmerTest to well beyond print precision. Type III hypotheses are lmerTest's: for each term, the
Kronecker product over its factors of the treatment differences (level j - level 1) written in the sum-to-zero
coefficients (lmerTest maps its contr.treatment type III contrasts to the model's coding); the F statistic does not
depend on that choice of rows, the Satterthwaite df of a multi-df term does (Kenward-Roger's F and df do not).
`type3_table` and `fixed_table` take the tests to use: these (`Satterthwaite`) or `kenward_roger.KenwardRoger`.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats

from morphlab.analysis.mixed import design as ds
from morphlab.analysis.mixed.numdiff import jacobian
from morphlab.errors import InputError

EIGEN_TOL = 1e-8  # lmerTest's tolerance on the Hessian's eigenvalues


class FTest(NamedTuple):
    """An F test of L beta = 0: F, numerator df, denominator df and the Wald F before any scaling.

    `wald` = (L beta)' (L C L')^-1 (L beta) / num_df with C the test's covariance of beta (`vcov`); the mean square
    is wald * sigma². Satterthwaite's F is `wald`; Kenward-Roger's is `wald` times its scaling lambda."""

    F: float
    num_df: int
    den_df: float
    wald: float


class Satterthwaite:
    """Satterthwaite df of contrasts of one fitted LMM (ProfiledDeviance at its optimum)."""

    def __init__(self, dev, theta: np.ndarray, sigma: float):
        varpar = np.append(theta, sigma)
        H = jacobian(dev.varpar_grad, varpar)
        H = 0.5 * (H + H.T)
        values, vectors = np.linalg.eigh(H)
        self.notes = []
        neg = values < -EIGEN_TOL
        zero = np.abs(values) <= EIGEN_TOL
        if neg.any():
            self.notes.append(
                f"Model failed to converge with {neg.sum()} negative eigenvalue(s): "
                + " ".join(f"{v:.1e}" for v in values[neg])
            )
        if zero.any():
            self.notes.append(
                f"Model may not have converged with {zero.sum()} eigenvalue(s) close to zero: "
                + " ".join(f"{v:.1e}" for v in values[zero])
            )
        pos = values > EIGEN_TOL
        self.vcov_varpar = 2.0 * (vectors[:, pos] / values[pos]) @ vectors[:, pos].T
        self.vcov_beta, self.jac = dev.covbeta_jacobian(varpar)

    @property
    def vcov(self) -> np.ndarray:
        """The covariance of beta its tests use (the model's, unadjusted)."""
        return self.vcov_beta

    def df(self, L: np.ndarray) -> np.ndarray:
        """Satterthwaite df of each row of L (m, p) as a one-dimensional contrast."""
        L = np.atleast_2d(L)
        var = np.einsum("ip,pq,iq->i", L, self.vcov_beta, L)
        g = np.einsum("ip,tpq,iq->it", L, self.jac, L)
        return 2.0 * var**2 / np.einsum("it,ts,is->i", g, self.vcov_varpar, g)

    def f_test(self, L: np.ndarray, beta: np.ndarray) -> FTest:
        """F statistic, numerator df (rank of L cov(beta) L') and Satterthwaite denominator df of L beta = 0."""
        L = np.atleast_2d(L)
        if L.shape[0] == 1:
            est = float(L[0] @ beta)
            F = est**2 / float(L[0] @ self.vcov_beta @ L[0])
            return FTest(F, 1, float(self.df(L)[0]), F)
        values, vectors = np.linalg.eigh(L @ self.vcov_beta @ L.T)
        values, vectors = values[::-1], vectors[:, ::-1]  # decreasing, as R's eigen()
        keep = values > max(np.sqrt(np.finfo(float).eps) * values[0], 0.0)
        q = int(keep.sum())
        PtL = vectors[:, keep].T @ L
        d = values[keep]
        F = float(np.sum((PtL @ beta) ** 2 / d)) / q
        nu = self.df(PtL)
        return FTest(F, q, _f_ddf(nu), F)


def _f_ddf(nu: np.ndarray) -> float:
    if nu.size == 1:
        return float(nu[0])
    if np.all(np.abs(np.diff(nu)) < 1e-8):
        return float(nu.mean())
    if np.any(nu <= 2):
        return 2.0
    E = float(np.sum(nu / (nu - 2)))
    return 2 * E / (E - nu.size)


def treatment_differences(k: int) -> np.ndarray:
    """(k-1, k-1): level j minus level 1 (j = 2..k) in contr.sum coefficients."""
    coding = np.vstack([np.eye(k - 1), -np.ones((1, k - 1))])
    return coding[1:] - coding[0]


def doolittle_rows(xtx: np.ndarray) -> np.ndarray:
    """Rows of L' for XtX = L D L' (L unit lower triangular; lmerTest's doolittle(), entries below 1e-6 zeroed)."""
    chol = np.linalg.cholesky(xtx)
    L = chol / np.diag(chol)
    L[np.abs(L) < 1e-6] = 0.0
    return L.T


def type3_contrasts(fitted) -> dict[str, np.ndarray]:
    """Term label -> its type III hypothesis rows (on all p coefficients).

    A model with one term gets lmerTest's type I rows (the Doolittle factorisation of X'X), as lmerTest's
    type III code returns for such a model; the F test is the same, the Satterthwaite df of a multi-df term
    is not."""
    terms, factors, assign = fitted.fixed_terms, fitted.factors, fitted.assign
    if len(terms) == 1:
        return {ds.term_label(terms[0]): doolittle_rows(fitted.xtx)[assign == 1]}
    present = {frozenset(t) for t in terms}
    out = {}
    for i, term in enumerate(terms, start=1):
        missing = [
            s for r in range(1, len(term)) for s in map(frozenset, itertools.combinations(term, r)) if s not in present
        ]
        if missing:
            raise InputError(
                "fixed",
                ds.term_label(term),
                "type III tests need every lower-order term of an interaction, found "
                f"{':'.join(sorted(missing[0]))!r} missing",
            )
        block = np.ones((1, 1))
        for f in term:  # first factor varies fastest: the new factor is the outer Kronecker factor
            block = np.kron(treatment_differences(len(factors.levels[f])), block)
        L = np.zeros((block.shape[0], assign.size))
        L[:, assign == i] = block
        out[ds.term_label(term)] = L
    return out


def type3_table(fitted, tests=None) -> pd.DataFrame:
    """lmerTest's anova(m, type = 3): effect, sum_sq, mean_sq, num_df, den_df, F, p.

    `tests` gives the F tests: `fitted.satterthwaite` (the default) or a `kenward_roger.KenwardRoger`
    (lmerTest's ddf = "Kenward-Roger": the mean square from the adjusted covariance, F scaled)."""
    tests = fitted.satterthwaite if tests is None else tests
    rows = []
    for label, L in type3_contrasts(fitted).items():
        F, q, ddf, wald = tests.f_test(L, fitted.beta)
        ms = wald * fitted.sigma**2
        rows.append((label, ms * q, ms, float(q), ddf, F, float(stats.f.sf(F, q, ddf))))
    return pd.DataFrame(rows, columns=["effect", "sum_sq", "mean_sq", "num_df", "den_df", "F", "p"])


def fixed_table(fitted, tests=None) -> pd.DataFrame:
    """lmerTest's summary() coefficients: term, estimate, se, df, t, p.

    `tests` as in `type3_table`: Satterthwaite df (default), or Kenward-Roger SEs (adjusted covariance) and df."""
    tests = fitted.satterthwaite if tests is None else tests
    L = np.eye(fitted.beta.size)
    se = np.sqrt(np.diag(tests.vcov))
    df = tests.df(L)
    t = fitted.beta / se
    return pd.DataFrame(
        {
            "term": fitted.columns,
            "estimate": fitted.beta,
            "se": se,
            "df": df,
            "t": t,
            "p": 2.0 * stats.t.sf(np.abs(t), df),
        }
    )
