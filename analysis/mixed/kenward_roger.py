"""Kenward-Roger adjusted covariance and denominator df of the fixed effects of a REML fit, as pbkrtest.

Kenward & Roger (1997) as pbkrtest implements it (Halekoh & Højsgaard 2014; `vcovAdj`, `KRmodcomp`, `Lb_ddf`).
The covariance of y is Sigma = sum_i gamma_i G_i: gamma the variance and covariance parameters of each random
term (VarCorr's lower triangle, column by column, as lme4's theta) with G_i = Z D_i Z' (D_i the 0/1 pattern of
the parameter in Lambda Lambda'), and the residual variance with G = I. With Phi = (X' Sigma^-1 X)^-1,

    P_i = -X' Sigma^-1 G_i Sigma^-1 X,   Q_ij = X' Sigma^-1 G_i Sigma^-1 G_j Sigma^-1 X,
    I_ij = tr(Sigma^-1 G_i Sigma^-1 G_j) - 2 tr(Phi Q_ij) + tr(Phi P_i Phi P_j),   W = 2 I^-1
    Phi_A = Phi + 2 Phi (sum_ij W_ij (Q_ij - P_i Phi P_j)) Phi

(I is twice the expected REML information; W the asymptotic covariance of gamma; the R_ij term of the paper is
zero because Sigma is linear in gamma; a generalised inverse of I where it is singular, as pbkrtest). For a
hypothesis L beta = 0 of rank q, Theta = L'(L Phi L')^-1 L, U_i = Theta Phi P_i Phi, A1 = sum_ij W_ij tr U_i tr U_j
and A2 = sum_ij W_ij tr(U_i U_j) give the denominator df m and the scaling lambda of
F = lambda (L beta)'(L Phi_A L')^-1 (L beta) / q; a single contrast l gets SE sqrt(l' Phi_A l) and m with q = 1.

pbkrtest forms Sigma^-1 as a dense n x n matrix; here Sigma = sigma² V, V = I + K K' (K = Z Lambda) and
V^-k = I - K (M^-1 + ... + M^-k) K' with M = I + K'K (lme4's PLS matrix), so every product above comes from the
cross products Z'Z, Z'X, X'X at O(q³ + q² p) whatever the number of rows.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from morphlab.analysis.mixed.satterthwaite import FTest
from morphlab.errors import InputError

SINGULAR_INFO = 1e-10  # pbkrtest: a generalised inverse of I when its smallest |eigenvalue| is below this


def require_reml(reml: bool, function: str, argument: str) -> None:
    """InputError unless the fit is REML (lmerTest refuses Kenward-Roger for ML fits)."""
    if not reml:
        raise InputError(
            function, argument, "Kenward-Roger's method is only available for REML fits (reml=True), found an ML fit"
        )


def kr_df(A1: np.ndarray, A2: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Denominator df m and F scaling lambda from A1, A2 of a rank-q hypothesis (pbkrtest's .KR_adjust)."""
    A1, A2 = np.asarray(A1, dtype=float), np.asarray(A2, dtype=float)
    B = (A1 + 6.0 * A2) / (2.0 * q)
    g = ((q + 1) * A1 - (q + 4) * A2) / ((q + 2) * A2)
    den = 3.0 * q + 2.0 * (1.0 - g)
    V0 = 1.0 + g / den * B
    V1 = 1.0 - (q - g) / den * B
    V2 = 1.0 - (q + 2 - g) / den * B
    V0 = np.where(np.abs(V0) < 1e-10, 0.0, V0)
    x = 1.0 - A2 / q
    ratio = np.where((np.abs(x) < 1e-14) & (np.abs(V1) < 1e-14), 1.0, x / V1)  # pbkrtest's .divZero
    rho = ratio**2 * V0 / V2 / q
    m = 4.0 + (q + 2) / (q * rho - 1.0)
    scale = np.where(np.abs(m - 2.0) < 0.01, 1.0, m * x / (m - 2.0))
    return m, scale


class KenwardRoger:
    """Kenward-Roger covariance of beta (`vcov`, Phi_A) and df of contrasts of one REML fit.

    Parameters
    ----------
    dev : lmm.ProfiledDeviance
        The model's deviance (REML).
    theta, sigma
        The REML estimates.
    """

    def __init__(self, dev, theta: np.ndarray, sigma: float):
        re, q, n = dev.re, dev.q, dev.n
        s = dev.solve(theta)
        lam = s["lam"]
        Minv = linalg.cho_solve((s["chol"], True), np.eye(q))
        Minv2 = Minv @ Minv
        KtZ, KtX = lam.T @ dev.ZtZ, lam.T @ dev.ZtX

        def cross(S, KtL, KtR, LR, k):  # L' Sigma^-k R for L, R among Z and X
            return (LR - KtL.T @ S @ KtR) / sigma ** (2 * k)

        S2 = Minv + Minv2
        A, B = cross(Minv, KtZ, KtZ, dev.ZtZ, 1), cross(Minv, KtZ, KtX, dev.ZtX, 1)
        A2, B2 = cross(S2, KtZ, KtZ, dev.ZtZ, 2), cross(S2, KtZ, KtX, dev.ZtX, 2)
        C = cross(Minv, KtX, KtX, dev.XtX, 1)
        C2 = cross(S2, KtX, KtX, dev.XtX, 2)
        C3 = cross(S2 + Minv2 @ Minv, KtX, KtX, dev.XtX, 3)
        tr_res = (n - q + np.sum(Minv * Minv)) / sigma**4  # tr(Sigma^-2)

        # D_i = sum over the parameter's entries of e_R e_C' (both orders for a covariance): D_i B, D_i A by rows
        off = re.rows != re.cols
        par = np.concatenate([re.index, re.index[off]])
        R = np.concatenate([re.rows, re.cols[off]])
        Ci = np.concatenate([re.cols, re.rows[off]])
        m = dev.ntheta
        DB = np.zeros((m, q, B.shape[1]))
        DB[par, R] = B[Ci]
        DA = np.zeros((m, q, q))
        DA[par, R] = A[Ci]

        p = B.shape[1]
        k = m + 1  # the random-effect parameters, then the residual variance
        P = np.empty((k, p, p))
        P[:m] = -np.einsum("ap,iaq->ipq", B, DB)
        P[m] = -C2
        Q = np.empty((k, k, p, p))
        Q[:m, :m] = np.einsum("iap,ab,jbq->ijpq", DB, A, DB, optimize=True)
        Q[:m, m] = np.einsum("iap,aq->ipq", DB, B2)
        Q[m, :m] = np.transpose(Q[:m, m], (0, 2, 1))
        Q[m, m] = C3
        K = np.empty((k, k))
        K[:m, :m] = np.einsum("iab,jba->ij", DA, DA)
        K[:m, m] = K[m, :m] = np.bincount(par, weights=A2[Ci, R], minlength=m)
        K[m, m] = tr_res

        Phi = linalg.cho_solve((linalg.cholesky(C, lower=True), True), np.eye(p))
        PhiP = np.einsum("ab,ibc->iac", Phi, P)
        info = K - 2.0 * np.einsum("ab,ijba->ij", Phi, Q) + np.einsum("iab,jba->ij", PhiP, PhiP)
        info = 0.5 * (info + info.T)
        if np.abs(np.linalg.eigvalsh(info)).min() > SINGULAR_INFO:
            W = 2.0 * np.linalg.inv(info)
        else:
            W = 2.0 * np.linalg.pinv(info, rcond=np.sqrt(np.finfo(float).eps), hermitian=True)  # MASS::ginv
        W = 0.5 * (W + W.T)
        # sum_ij W_ij (Q_ij - P_i Phi P_j), with P_i Phi = (Phi P_i)'
        U = np.einsum("ij,ijab->ab", W, Q) - np.einsum("ij,iba,jbc->ac", W, PhiP, P)
        self.vcov_unadjusted = Phi
        self.vcov = Phi + 2.0 * Phi @ U @ Phi
        self.W = W
        self.dphi = PhiP @ Phi  # Phi P_i Phi

    def df(self, L: np.ndarray) -> np.ndarray:
        """Kenward-Roger df of each row of L (m, p) as a one-dimensional contrast (pbkrtest's Lb_ddf)."""
        L = np.atleast_2d(L)
        v = np.einsum("ip,pq,iq->i", L, self.vcov_unadjusted, L)
        g = np.einsum("np,ipq,nq->ni", L, self.dphi, L)
        A = np.einsum("ni,ij,nj->n", g, self.W, g) / v**2
        return kr_df(A, A, 1)[0]

    def f_test(self, L: np.ndarray, beta: np.ndarray) -> FTest:
        """Scaled F, numerator df (rank of L), Kenward-Roger df and the unscaled Wald F of L beta = 0 (KRmodcomp)."""
        L = np.atleast_2d(L)
        q = int(np.linalg.matrix_rank(L))
        Theta = L.T @ np.linalg.solve(L @ self.vcov_unadjusted @ L.T, L)
        U = np.einsum("ab,ibc->iac", Theta, self.dphi)
        tr = np.einsum("iaa->i", U)
        A1 = tr @ self.W @ tr
        A2 = np.einsum("ij,iab,jba->", self.W, U, U)
        ddf, scale = kr_df(A1, A2, q)
        est = L @ beta
        wald = float(est @ np.linalg.solve(L @ self.vcov @ L.T, est)) / q
        return FTest(float(scale) * wald, q, float(ddf), wald)
