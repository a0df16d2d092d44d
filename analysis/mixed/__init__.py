"""morphlab.analysis.mixed: linear and cumulative-link mixed models with crossed random effects.

- `lmm`: linear mixed model as lme4::lmer (REML/ML by profiled deviance) with lmerTest's type III F tests and
  Satterthwaite df (`lmm.py`, `satterthwaite.py`), or with `ddf="kenward-roger"` (REML only) Kenward-Roger's
  adjusted covariance, scaled F and df as pbkrtest computes them (`kenward_roger.py`);
- `emmeans`, `emm_contrasts`: estimated marginal means and pairwise contrasts (Tukey, Holm) as emmeans, SE and df
  by `df="satterthwaite"` or `"kenward-roger"` (default: the fit's `ddf`) (`emmeans.py`);
- `clmm`: cumulative-link mixed model as ordinal::clmm (Laplace; adaptive Gauss-Hermite quadrature with one
  grouping factor) with likelihood-ratio tests and cell probabilities (`clmm.py`);
- `design.py`: model terms and matrices with sum-to-zero contrasts; `numdiff.py`: numerical derivatives.

The public functions are exported by `morphlab.analysis` (`morphlab.analysis.lmm`, ...); the modules here keep
their names (`morphlab.analysis.mixed.lmm` is the module). Validated against R on the designs in tests/data/mixed
(tests/test_mixed.py, tests/test_mixed_kr.py).
"""
