"""morphlab.analysis.mixed: linear and cumulative-link mixed models with crossed random effects.

- `lmm`: linear mixed model as lme4::lmer (REML/ML by profiled deviance) with lmerTest's type III F tests and
  Satterthwaite df (`lmm.py`, `satterthwaite.py`);
- `emmeans`, `emm_contrasts`: estimated marginal means and pairwise contrasts (Tukey, Holm) as emmeans
  (`emmeans.py`);
- `clmm`: cumulative-link mixed model as ordinal::clmm (Laplace; adaptive Gauss-Hermite quadrature with one
  grouping factor) with likelihood-ratio tests and cell probabilities (`clmm.py`);
- `design.py`: model terms and matrices with sum-to-zero contrasts; `numdiff.py`: numerical derivatives.

The public functions are exported by `morphlab.analysis` (`morphlab.analysis.lmm`, ...); the modules here keep
their names (`morphlab.analysis.mixed.lmm` is the module). Validated against R on the designs in tests/data/mixed
(tests/test_mixed.py).
"""
