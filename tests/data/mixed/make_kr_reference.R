# Kenward-Roger reference values for morphlab.analysis.mixed (tests/test_mixed_kr.py).
#
#   Rscript tests/data/mixed/make_kr_reference.R [OUT_DIR]
#
# Refits every LMM design of designs.csv (REML; Kenward-Roger needs a REML fit) and writes OUT_DIR/kr_reference.csv
# (default: beside this script), one row per reported quantity,
#   design, fit, table, key, quantity, value   (fit = "kr"; value with 15 significant digits)
# Tables: fixef (lmerTest summary(m, ddf = "Kenward-Roger")), anova (lmerTest anova(m, type = 3,
# ddf = "Kenward-Roger")), emmeans and contrast (emmeans with lmer.df = "kenward-roger": adjusted covariance and
# pbkrtest::Lb_ddf df; pairs with Tukey and Holm), and kr (pbkrtest::KRmodcomp of each type III hypothesis:
# F.scaling and the unscaled F). Keys as in make_reference.R.
# Made with R 4.2.2, lme4 1.1-31, lmerTest 3.1-3, emmeans 1.8.4-1, pbkrtest 0.5.2 (Debian 12 packages
# r-base-core r-cran-lme4 r-cran-lmertest r-cran-emmeans r-cran-pbkrtest); package defaults otherwise.
suppressPackageStartupMessages({
  library(lme4)
  library(lmerTest)
  library(emmeans)
  library(pbkrtest)
})
emm_options(lmer.df = "kenward-roger")
here <- dirname(normalizePath(sub("^--file=", "", grep("^--file=", commandArgs(FALSE), value = TRUE))))
source(file.path(here, "reference_common.R"))

kr_fit <- function(name, d, fixed, random, emm_specs) {
  m <- lmer(as.formula(paste("rating ~", fixed, "+", random)), data = d, REML = TRUE)
  a <- lmm_tests(name, "kr", m, "Kenward-Roger")
  hyp <- attr(a, "hypotheses")
  for (term in names(hyp)) {
    kr <- KRmodcomp(m, hyp[[term]])
    add(name, "kr", "kr", term, "F.scaling", getKR(kr, "F.scaling"))
    add(name, "kr", "kr", term, "FstatU", getKR(kr, "FstatU"))
  }
  lmm_emmeans(name, "kr", m, emm_specs)
}

designs <- read_designs()
for (r in seq_len(nrow(designs))) {
  ds <- designs[r, ]
  if (ds$kind != "lmm") next
  kr_fit(ds$name, read_design(ds$name), ds$fixed, ds$random, strsplit(ds$emmeans, ";", fixed = TRUE)[[1]])
}
write_rows("kr_reference.csv")
