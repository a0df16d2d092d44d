"""Cumulative-link mixed model for ordinal ratings with random intercepts, as R's ordinal::clmm.

P(Y <= j | b) = F(alpha_j - x'beta - sum_g tau_g v_g), v_g ~ N(0, 1) per level of each grouping factor g, F the
logistic (logit link) or normal (probit) distribution function; thresholds alpha_1 < ... < alpha_{J-1} ("1|2",
"2|3", ... as ordinal names them), fixed effects beta without an intercept (sum-to-zero contrasts), random-effect
standard deviations tau_g. The log-likelihood integrates the random effects out:

- several grouping factors (crossed): the Laplace approximation (ordinal's nAGQ = 1): with v the conditional mode
  (Newton iterations, as ordinal's update.u) and D = I + Lambda Z'W Z Lambda the Hessian of the penalised
  negative log-likelihood at the mode, -logLik = -sum log p(y | v) + |v|²/2 + log|D|/2;
- one grouping factor: adaptive Gauss-Hermite quadrature with `nagq` nodes per level (ordinal's nAGQ > 1),
  centred at each level's mode and scaled by its curvature, or the Laplace approximation with nagq = 1.

The parameters are optimised by L-BFGS-B (thresholds as alpha_1 and log increments; tau >= 0) with central-difference
gradients; standard errors come from the Hessian of -logLik in (alpha, beta, tau) by central second differences
(ordinal's deriv12, step 1e-4). Each term is tested by a likelihood-ratio test against the model without its
columns of the sum-coded design (as afex::mixed(method = "LRT") does: a main effect is tested with its interactions
kept). Category probabilities per cell are at the random effects 0, with delta-method SEs from the (alpha, beta)
block of the covariance (as emmeans(mode = "prob")).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import linalg, optimize, special, stats

from morphlab.analysis.mixed import design as ds
from morphlab.analysis.mixed.lmm import MixedModelWarning, _random_terms
from morphlab.analysis.mixed.numdiff import hessian, jacobian
from morphlab.errors import InputError

LINKS = ("logit", "probit")
GRAD_TOL = 1e-3  # max|gradient| of -logLik at the optimum above which the fit is reported as not converged
INNER_TOL = 1e-10  # max|gradient| of the conditional mode


def _link(name: str):
    """Function x -> (cdf, pdf, pdf', pdf'') of the link's distribution (densities 0 at +-inf)."""
    if name == "logit":

        def parts(x):
            e = special.expit(x)
            pdf = e * (1.0 - e)
            return e, pdf, pdf * (1.0 - 2.0 * e), pdf * (1.0 - 6.0 * e * (1.0 - e))

    else:

        def parts(x):
            finite = np.isfinite(x)
            xf = np.where(finite, x, 0.0)
            pdf = np.where(finite, np.exp(-0.5 * xf * xf) / np.sqrt(2.0 * np.pi), 0.0)
            return special.ndtr(x), pdf, -xf * pdf, (xf * xf - 1.0) * pdf

    return parts


class LaplaceClmm:
    """-logLik of one CLMM as a function of (alpha, beta, tau); arrays only."""

    def __init__(
        self, y: np.ndarray, X: np.ndarray, groups: list[np.ndarray], n_levels: list[int], J: int, link: str, nagq: int
    ):
        self.y, self.X, self.J = y, X, J
        self.n, self.p = X.shape
        self.groups, self.n_levels = groups, n_levels
        self.G = len(groups)
        self.offsets = np.concatenate([[0], np.cumsum(n_levels)])
        self.q = int(self.offsets[-1])
        self.parts = _link(link)
        self.nagq = nagq
        if nagq > 1:
            x, w = np.polynomial.hermite.hermgauss(nagq)
            self.nodes, self.log_weights = x, np.log(w) + x**2
        self.v = np.zeros(self.q)
        self.inner_failures = 0
        # the pair index of every two grouping factors, for the off-diagonal blocks of Z'WZ
        self.pairs = [(a, b, groups[a] * n_levels[b] + groups[b]) for a in range(self.G) for b in range(a + 1, self.G)]
        self.k = J - 1 + self.p + self.G

    def split(self, par):
        a = par[: self.J - 1]
        return a, par[self.J - 1 : self.J - 1 + self.p], par[self.J - 1 + self.p :]

    def bounds_args(self, alpha, eta):
        """Upper and lower arguments alpha_y - eta, alpha_{y-1} - eta (+-inf at the ends)."""
        full = np.concatenate([[-np.inf], alpha, [np.inf]])
        return full[self.y + 1] - eta, full[self.y] - eta

    def _b(self, v, tau):
        return sum(tau[g] * v[self.offsets[g] + self.groups[g]] for g in range(self.G))

    def _cond(self, up, lo, full=False):
        """log f, A - B and w per observation (A = pdf(up) / f, B = pdf(lo) / f, w = -d² log f / d eta²);
        with full=True also the pieces of the gradient (`_laplace_grad`)."""
        Fu, pu, du, su = self.parts(up)
        Fl, pl, dl, sl = self.parts(lo)
        f = Fu - Fl
        with np.errstate(divide="ignore", invalid="ignore"):
            logf = np.log(f)
            A, B = pu / f, pl / f
            Q = (du - dl) / f
        amb = A - B
        w = amb**2 - Q
        if not full:
            return logf, amb, w
        # derivatives of w and of s = d log f / d eta in the upper and lower arguments
        w_u = 2 * amb * (du / f - A * A + A * B) - su / f + Q * A
        w_l = 2 * amb * (A * B - dl / f - B * B) + sl / f - Q * B
        s_u = -(du / f - A * A + A * B)
        s_l = -(A * B - dl / f - B * B)
        return logf, amb, w, A, B, w_u, w_l, s_u, s_l

    def _mt(self, x, tau):
        """M' x for M = Z Lambda (q)."""
        return np.concatenate([tau[g] * np.bincount(self.groups[g], x, self.n_levels[g]) for g in range(self.G)])

    def _ztwz(self, w):
        """K = Z' diag(w) Z (dense q x q; diagonal blocks diagonal, one block per pair of grouping factors)."""
        K = np.zeros((self.q, self.q))
        for g in range(self.G):
            o = self.offsets[g]
            idx = np.arange(o, o + self.n_levels[g])
            K[idx, idx] = np.bincount(self.groups[g], w, self.n_levels[g])
        for a, b, pair in self.pairs:
            block = np.bincount(pair, w, self.n_levels[a] * self.n_levels[b]).reshape(self.n_levels[a], -1)
            oa, ob = self.offsets[a], self.offsets[b]
            K[oa : oa + self.n_levels[a], ob : ob + self.n_levels[b]] = block
            K[ob : ob + self.n_levels[b], oa : oa + self.n_levels[a]] = block.T
        return K

    def _d(self, w, tau):
        """D = I + Lambda K Lambda."""
        lam = self._tau_vec(tau)
        D = lam[:, None] * self._ztwz(w) * lam[None, :]
        D[np.diag_indices_from(D)] += 1.0
        return D

    def _tau_vec(self, tau):
        return np.repeat(tau, self.n_levels)

    def _level_values(self, x):
        """(n, G): x at each observation's level of each grouping factor."""
        return np.stack([x[self.offsets[g] + self.groups[g]] for g in range(self.G)], axis=1)

    def mode(self, alpha, beta, tau, v0):
        """Conditional mode of v by Newton steps with step halving (ordinal's update.u); (v, logf, w, ok)."""
        fixed = self.X @ beta
        v = v0.copy()

        def h(v):
            up, lo = self.bounds_args(alpha, fixed + self._b(v, tau))
            logf, amb, w = self._cond(up, lo)
            return -logf.sum() + 0.5 * v @ v, logf, amb, w

        val, logf, amb, w = h(v)
        if not np.isfinite(val):
            return v, logf, w, False
        for _ in range(50):
            grad = self._mt(amb, tau) + v
            if np.abs(grad).max(initial=0.0) < INNER_TOL:
                return v, logf, w, True
            if self.G == 1:
                step = grad / (1.0 + tau[0] ** 2 * np.bincount(self.groups[0], w, self.q))
            else:
                try:
                    step = linalg.cho_solve(linalg.cho_factor(self._d(w, tau), lower=True), grad)
                except linalg.LinAlgError:
                    return v, logf, w, False
            factor = 1.0
            for _ in range(30):
                trial = v - factor * step
                tval, tlogf, tamb, tw = h(trial)
                if tval <= val:
                    break
                factor /= 2
            else:
                return v, logf, w, False
            if val - tval < 1e-15 * max(1.0, abs(val)) and np.abs(grad).max() < 1e-6:
                v, val, logf, amb, w = trial, tval, tlogf, tamb, tw
                return v, logf, w, True
            v, val, logf, amb, w = trial, tval, tlogf, tamb, tw
        return v, logf, w, bool(np.abs(self._mt(amb, tau) + v).max() < 1e-6)

    def nll(self, par) -> float:
        alpha, beta, tau = self.split(np.asarray(par, dtype=float))
        if np.any(np.diff(alpha) <= 0):
            return np.inf
        v, logf, w, ok = self.mode(alpha, beta, tau, self.v)
        if not ok:
            self.inner_failures += 1
            v, logf, w, ok = self.mode(alpha, beta, tau, np.zeros(self.q))
            if not ok or not np.all(np.isfinite(logf)):
                return np.inf
        self.v = v
        if self.nagq > 1:
            return self._agq(alpha, beta, tau, v, w)
        if self.G == 1:
            return float(
                -logf.sum() + 0.5 * v @ v + 0.5 * np.log1p(tau[0] ** 2 * np.bincount(self.groups[0], w, self.q)).sum()
            )
        try:
            chol = linalg.cholesky(self._d(w, tau), lower=True)
        except linalg.LinAlgError:
            return np.inf
        return float(-logf.sum() + 0.5 * v @ v + np.log(np.diag(chol)).sum())

    def nll_grad(self, par) -> tuple[float, np.ndarray]:
        """-logLik and its gradient: exact for the Laplace approximation, central differences for quadrature."""
        value = self.nll(par)
        if not np.isfinite(value):
            return value, np.zeros(self.k)
        if self.nagq > 1:
            return value, _central_grad(self.nll, np.asarray(par, dtype=float))
        return value, self.laplace_grad(par)

    def laplace_grad(self, par) -> np.ndarray:
        """Exact gradient of the Laplace -logLik in (alpha, beta, tau), the mode moving with the parameters.

        d/dphi [-l(v) + |v|²/2] at the mode is the partial derivative; d/dphi log|D|/2 has a direct part and one
        through the mode, dv/dphi = -D^-1 d(grad_v)/dphi, which enters as z = D^-1 M' (h (w_u + w_l)) / 2 with
        h_i = (M D^-1 M')_ii; w_u, w_l are the derivatives of w in the upper and lower arguments."""
        alpha, beta, tau = self.split(np.asarray(par, dtype=float))
        v = self.v
        eta = self.X @ beta + self._b(v, tau)
        up, lo = self.bounds_args(alpha, eta)
        logf, amb, w, A, B, w_u, w_l, s_u, s_l = self._cond(up, lo, full=True)
        lam = self._tau_vec(tau)
        K = self._ztwz(w)
        D = lam[:, None] * K * lam[None, :]
        D[np.diag_indices_from(D)] += 1.0
        Dinv = linalg.cho_solve(linalg.cho_factor(D, lower=True), np.eye(self.q))
        idx = np.stack([self.offsets[g] + self.groups[g] for g in range(self.G)], axis=1)  # (n, G)
        tl = tau[None, :]
        h = np.einsum(
            "ig,ih,igh->i", tl * np.ones_like(idx), tl * np.ones_like(idx), Dinv[idx[:, :, None], idx[:, None, :]]
        )
        c = 0.5 * self._mt(h * (w_u + w_l), tau)
        z = Dinv @ c
        r = (tl * self._level_values(z)).sum(axis=1)
        e_u = -A + 0.5 * h * w_u - r * s_u
        e_l = B + 0.5 * h * w_l - r * s_l
        J = self.J
        y = self.y
        ga = np.bincount(y[y <= J - 2], e_u[y <= J - 2], J - 1) + np.bincount(y[y >= 1] - 1, e_l[y >= 1], J - 1)
        gb = -self.X.T @ (e_u + e_l)
        s = -amb
        direct = np.einsum("km,m,mk->k", Dinv, lam, K)  # diag(D^-1 Lambda K)
        gt = np.array(
            [
                -((e_u + e_l) * v[idx[:, g]]).sum()
                + direct[self.offsets[g] : self.offsets[g + 1]].sum()
                - (s * z[idx[:, g]]).sum()
                for g in range(self.G)
            ]
        )
        return np.concatenate([ga, gb, gt])

    def _agq(self, alpha, beta, tau, v, w):
        """Adaptive Gauss-Hermite quadrature of each level's integral (one grouping factor)."""
        g, m = self.groups[0], self.n_levels[0]
        curv = 1.0 + tau[0] ** 2 * np.bincount(g, w, m)
        scale = np.sqrt(2.0 / curv)  # (m,)
        nodes = v[:, None] + scale[:, None] * self.nodes[None, :]  # (m, K)
        fixed = self.X @ beta
        eta = fixed[:, None] + tau[0] * nodes[g]  # (n, K)
        full = np.concatenate([[-np.inf], alpha, [np.inf]])
        up = full[self.y + 1][:, None] - eta
        lo = full[self.y][:, None] - eta
        with np.errstate(divide="ignore"):
            logf = np.log(self.parts(up)[0] - self.parts(lo)[0])
        per_level = np.stack([np.bincount(g, logf[:, k], m) for k in range(self.nagq)], axis=1)
        terms = per_level + self.log_weights[None, :] + np.log(scale)[:, None] + stats.norm.logpdf(nodes)
        return float(-special.logsumexp(terms, axis=1).sum())


def _to_internal(par, J):
    a = par[: J - 1]
    return np.concatenate([[a[0]], np.log(np.diff(a)), par[J - 1 :]])


def _from_internal(x, J):
    a = np.cumsum(np.concatenate([[x[0]], np.exp(x[1 : J - 1])]))
    return np.concatenate([a, x[J - 1 :]])


def _central_grad(fun, x, h=1e-5):
    steps = h * np.maximum(np.abs(x), 1.0)
    out = np.empty_like(x)
    for i, s in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = s
        out[i] = (fun(x + e) - fun(x - e)) / (2 * s)
    return out


def fit_clmm(model: LaplaceClmm, start: np.ndarray) -> tuple[np.ndarray, float, list[str]]:
    """Maximum (approximate) likelihood parameters, -logLik and convergence notes."""
    J = model.J
    if model.nagq > 1:  # start quadrature from the Laplace fit (exact gradient: cheap), then refine
        model.nagq = 1
        start, _, _ = fit_clmm(model, start)
        model.nagq = len(model.nodes)

    def fun_grad(x):
        value, g = model.nll_grad(_from_internal(x, J))
        # chain rule of alpha_j = x_0 + sum_{1 <= k <= j} exp(x_k)
        ga = g[: J - 1]
        tail = np.cumsum(ga[::-1])[::-1]
        gx = g.copy()
        gx[0] = tail[0]
        gx[1 : J - 1] = np.exp(x[1 : J - 1]) * tail[1:]
        return value, gx

    x0 = _to_internal(start, J)
    bounds = [(None, None)] * (model.k - model.G) + [(0.0, None)] * model.G
    res = optimize.minimize(
        fun_grad,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"ftol": 1e-15, "gtol": 1e-7, "maxiter": 1000},
    )
    par = _from_internal(res.x, J)
    notes = []
    value = model.nll(par)
    if not np.isfinite(value):
        raise InputError("clmm", None, "the likelihood could not be evaluated at the estimates (no fit)")
    value, grad = model.nll_grad(par)
    tau = par[-model.G :]
    free = np.ones(model.k, dtype=bool)
    free[-model.G :] = tau > 0
    if np.abs(grad[free]).max() > GRAD_TOL:
        notes.append(f"not converged: max|gradient| = {np.abs(grad[free]).max():.2g} ({res.message})")
    if model.inner_failures:
        notes.append(f"the conditional modes failed to converge {model.inner_failures} time(s) (restarted at 0)")
    return par, value, notes


@dataclass(frozen=True)
class ClmmResult:
    """A fitted cumulative-link mixed model (see `clmm`).

    Attributes
    ----------
    thresholds : DataFrame
        threshold ("1|2", ...), estimate, se, z, p.
    fixed : DataFrame
        term, estimate, se, z, p (Wald tests; sum-to-zero contrasts).
    variance : DataFrame
        group, variance, sd of each random intercept.
    lrt : DataFrame
        effect, chisq, df, p, loglik_reduced: likelihood-ratio test of each term.
    probabilities : DataFrame
        One row per cell of the fixed factors and rating category: prob, se, lower, upper (at random effects 0).
    loglik, link, nagq, method, n_obs, n_groups, converged, warnings, contrasts, formula, vcov
    """

    thresholds: pd.DataFrame
    fixed: pd.DataFrame
    variance: pd.DataFrame
    lrt: pd.DataFrame
    probabilities: pd.DataFrame
    loglik: float
    link: str
    nagq: int
    method: str
    n_obs: int
    n_groups: dict
    converged: bool
    warnings: tuple[str, ...]
    contrasts: str
    formula: str
    dropped_rows: int
    vcov: np.ndarray = field(repr=False)

    def __repr__(self) -> str:
        flags = "" if self.converged else " [not converged]"
        return f"ClmmResult({self.formula}, {self.link}, {self.method}, logLik {self.loglik:.2f}{flags})"


def clmm(
    data: pd.DataFrame,
    *,
    dv: str,
    fixed: str | Sequence[str],
    subject: str | None = None,
    stimulus: str | None = None,
    random: str | Sequence[str] | None = None,
    link: str = "logit",
    nagq: int | None = None,
    lrt: bool = True,
    level: float = 0.95,
    source: str = "data",
) -> ClmmResult:
    """Cumulative-link mixed model of ordinal ratings with random intercepts, as ordinal::clmm.

    Parameters
    ----------
    data : DataFrame
        Tidy data, one row per rating.
    dv : str
        Ordinal rating column: integers (or numbers) whose sorted distinct values are the ordered categories.
    fixed : str or sequence of str
        Fixed factor terms, e.g. ``"group * method"``.
    subject, stimulus : str, optional
        Without `random`: random intercepts ``(1 | subject) + (1 | stimulus)`` (each where given).
    random : str or sequence of str, optional
        Random intercepts written as in lme4, e.g. ``"(1 | participant) + (1 | stimulus)"``.
    link : {"logit", "probit"}
    nagq : int, optional
        Quadrature nodes: 1 = Laplace; > 1 = adaptive Gauss-Hermite (one grouping factor only). Default: 10
        with one grouping factor, the Laplace approximation with several.
    lrt : bool
        Likelihood-ratio test of each term (one refit per term).
    level : float
        Confidence level of the probability intervals.
    source : str
        Name of the data in error messages.

    Returns
    -------
    ClmmResult
    """
    if link not in LINKS:
        raise InputError("clmm", "link", f"expected one of {', '.join(LINKS)}, found {link!r}")
    terms = ds.parse_fixed(fixed)
    rterms = _random_terms(random, subject, stimulus, ())
    for r in rterms:
        if r.effects or not r.intercept:
            raise InputError(
                "clmm", "random", f"expected random intercepts (1 | group), found effects in ({r.group_name})"
            )
    cols = ds.model_columns(terms, rterms)
    frame, dropped = ds.prepare(data, dv, cols, source)
    categories = np.unique(frame[dv].to_numpy(dtype=float))
    J = categories.size
    if J < 3:
        raise InputError(source, f"column {dv!r}", f"expected at least 3 ordered categories, found {J}")
    if nagq is None:
        nagq = 10 if len(rterms) == 1 else 1
    if not isinstance(nagq, int | np.integer) or nagq < 1:
        raise InputError("clmm", "nagq", f"expected a whole number >= 1, found {nagq!r}")
    if nagq > 1 and len(rterms) > 1:
        raise InputError("clmm", "nagq", "adaptive quadrature needs one grouping factor; use nagq=1 (Laplace)")
    factor_names = tuple(dict.fromkeys(n for t in terms for n in t))
    factors = ds.factor_levels(frame, factor_names)
    ds.check_factors(factors, factor_names, source)
    ds.check_cells(frame, terms, factors, source)
    X, names, assign = ds.model_matrix(terms, True, factors, n=len(frame))
    X, names, assign = X[:, 1:], names[1:], assign[1:]
    if X.shape[1] and np.linalg.matrix_rank(X) < X.shape[1]:
        raise InputError(
            source, "fixed", "the fixed-effects design is rank deficient (a term is confounded with others)"
        )
    y = np.searchsorted(categories, frame[dv].to_numpy(dtype=float))
    groups, levels = zip(*(ds.group_codes(frame, r.group) for r in rterms), strict=True)
    n_levels = [len(lv) for lv in levels]
    labels = [f"{c:g}" for c in categories]

    def build(cols_keep):
        return LaplaceClmm(y, X[:, cols_keep], list(groups), n_levels, J, link, nagq)

    model = build(np.ones(X.shape[1], dtype=bool))
    cum = np.cumsum(np.bincount(y, minlength=J))[:-1] / len(y)
    inv = special.logit if link == "logit" else special.ndtri
    start = np.concatenate([inv(np.clip(cum, 1e-4, 1 - 1e-4)), np.zeros(X.shape[1]), np.full(len(rterms), 0.5)])
    par, value, notes = fit_clmm(model, start)
    loglik = -value
    alpha, beta, tau = model.split(par)
    free = np.concatenate([np.ones(J - 1 + X.shape[1], dtype=bool), tau > 1e-6])
    for r, t in zip(rterms, tau, strict=True):
        if t <= 1e-6:
            notes.append(f"random-intercept variance of {r.group_name!r} estimated at 0 (boundary)")
    if nagq == 1:
        H = jacobian(lambda z: model.nll_grad(_fill(par, free, z))[1][free], par[free], d=1e-4, r=2)
        H = 0.5 * (H + H.T)
    else:
        H = hessian(lambda z: model.nll(_fill(par, free, z)), par[free])
    model.nll(par)
    vcov = np.full((par.size, par.size), np.nan)
    eig = np.linalg.eigvalsh(H)
    hessian_ok = eig.min() > 0
    if not hessian_ok:
        notes.append(f"Hessian is not positive definite (smallest eigenvalue {eig.min():.2g}): SEs are unreliable")
    else:
        vcov[np.ix_(free, free)] = np.linalg.inv(H)
    se = np.sqrt(np.diag(vcov))
    z = par / se
    p = 2.0 * stats.norm.sf(np.abs(z))
    thr = slice(0, J - 1)
    fe = slice(J - 1, J - 1 + X.shape[1])
    thresholds = pd.DataFrame(
        {
            "threshold": [f"{labels[j]}|{labels[j + 1]}" for j in range(J - 1)],
            "estimate": alpha,
            "se": se[thr],
            "z": z[thr],
            "p": p[thr],
        }
    )
    fixed_tab = pd.DataFrame({"term": names, "estimate": beta, "se": se[fe], "z": z[fe], "p": p[fe]})
    variance = pd.DataFrame({"group": [r.group_name for r in rterms], "variance": tau**2, "sd": tau})
    lrt_rows = []
    if lrt:
        for i, term in enumerate(terms, start=1):
            keep = assign != i
            reduced = build(keep)
            start0 = np.concatenate([alpha, beta[keep], np.maximum(tau, 0.05)])
            par0, value0, notes0 = fit_clmm(reduced, start0)
            notes += [f"reduced model without {ds.term_label(term)}: {n}" for n in notes0]
            chisq = max(2.0 * (value0 - value), 0.0)
            df = int((~keep).sum())
            lrt_rows.append((ds.term_label(term), chisq, df, float(stats.chi2.sf(chisq, df)), -value0))
    lrt_tab = pd.DataFrame(lrt_rows, columns=["effect", "chisq", "df", "p", "loglik_reduced"])
    probs = _cell_probabilities(model, terms, factors, factor_names, alpha, beta, vcov, labels, level)
    formula = f"{dv} ~ {' + '.join(map(ds.term_label, terms)) or '1'} + " + " + ".join(
        f"(1 | {r.group_name})" for r in rterms
    )
    method = "Laplace" if nagq == 1 else f"adaptive Gauss-Hermite quadrature ({nagq} nodes)"
    for note in notes:
        warnings.warn(f"{formula}: {note}", MixedModelWarning, stacklevel=2)
    return ClmmResult(
        thresholds=thresholds,
        fixed=fixed_tab,
        variance=variance,
        lrt=lrt_tab,
        probabilities=probs,
        loglik=float(loglik),
        link=link,
        nagq=nagq,
        method=method,
        n_obs=len(frame),
        n_groups={r.group_name: m for r, m in zip(rterms, n_levels, strict=True)},
        converged=hessian_ok and not any(n.startswith("not converged") for n in notes),
        warnings=tuple(notes),
        contrasts=ds.CONTRASTS,
        formula=formula,
        dropped_rows=dropped,
        vcov=vcov,
    )


def _fill(par, free, z):
    out = par.copy()
    out[free] = z
    return out


def _cell_probabilities(model, terms, factors, factor_names, alpha, beta, vcov, labels, level) -> pd.DataFrame:
    """P(Y = j) per cell of the fixed factors at random effects 0, delta-method SE (emmeans mode = "prob")."""
    grid = ds.cell_grid(list(factor_names), factors)
    Xg, _, _ = ds.model_matrix(terms, True, factors, rows=grid, n=1)
    Xg = Xg[:, 1:]
    eta = Xg @ beta  # (c,)
    J = model.J
    arg = alpha[None, :] - eta[:, None]  # (c, J-1)
    cdf, dens = model.parts(arg)[:2]
    cum = np.concatenate([np.zeros((eta.size, 1)), cdf, np.ones((eta.size, 1))], axis=1)
    prob = np.diff(cum, axis=1)  # (c, J)
    k = J - 1 + beta.size
    # gradient of cum_j wrt (alpha, beta): dens_j at alpha_j, -dens_j x
    gcum = np.zeros((eta.size, J + 1, k))
    gcum[:, 1:J, : J - 1] = dens[:, :, None] * np.eye(J - 1)[None]
    gcum[:, 1:J, J - 1 :] = -dens[:, :, None] * Xg[:, None, :]
    gprob = np.diff(gcum, axis=1)  # (c, J, k)
    V = vcov[:k, :k]
    se = np.sqrt(np.einsum("cjk,kl,cjl->cj", gprob, V, gprob))
    zq = stats.norm.ppf(0.5 + level / 2)
    out = pd.DataFrame({f: np.repeat([factors.levels[f][i] for i in grid[f]], J) for f in factor_names})
    out["rating"] = np.tile(labels, eta.size)
    out["prob"] = prob.ravel()
    out["se"] = se.ravel()
    out["lower"] = np.clip(out["prob"] - zq * out["se"], 0, 1)
    out["upper"] = np.clip(out["prob"] + zq * out["se"], 0, 1)
    return out
