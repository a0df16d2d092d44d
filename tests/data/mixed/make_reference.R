# R reference values for morphlab.analysis.mixed (tests/test_mixed.py).
#
#   Rscript tests/data/mixed/make_reference.R [OUT_DIR]
#
# Reads designs.csv and the design CSVs beside this script (written by make_designs.py) and writes
# OUT_DIR/reference.csv (default: beside this script): one row per reported quantity,
#   design, fit, table, key, quantity, value   (value with 15 significant digits)
# Made with R 4.2.2, lme4 1.1-31, lmerTest 3.1-3, emmeans 1.8.4-1, ordinal 2022.11-16 (Debian 12 packages
# r-base-core r-cran-lme4 r-cran-lmertest r-cran-emmeans r-cran-ordinal); every fit uses the packages' defaults.
suppressPackageStartupMessages({
  library(lme4)
  library(lmerTest)
  library(emmeans)
  library(ordinal)
})
emm_options(lmer.df = "satterthwaite")  # lmerTest's df (the default, Kenward-Roger, needs pbkrtest)
here <- dirname(normalizePath(sub("^--file=", "", grep("^--file=", commandArgs(FALSE), value = TRUE))))
source(file.path(here, "reference_common.R"))

lmm_fit <- function(name, d, fixed, random, reml, emm_specs) {
  fit <- if (reml) "reml" else "ml"
  m <- lmer(as.formula(paste("rating ~", fixed, "+", random)), data = d, REML = reml)
  add(name, fit, "fit", "", "logLik", logLik(m))
  add(name, fit, "fit", "", "sigma", sigma(m))
  add(name, fit, "fit", "", "singular", isSingular(m))
  vc <- as.data.frame(VarCorr(m))
  for (i in seq_len(nrow(vc))) {
    key <- paste(vc$grp[i], vc$var1[i], ifelse(is.na(vc$var2[i]), "", vc$var2[i]), sep = "|")
    add(name, fit, "varcorr", key, "vcov", vc$vcov[i])
    add(name, fit, "varcorr", key, "sdcor", vc$sdcor[i])
  }
  lmm_tests(name, fit, m, "Satterthwaite")
  lmm_emmeans(name, fit, m, emm_specs)
}

clmm_options <- function(opt) {
  if (opt == "laplace") return(list(link = "logit", nAGQ = 1L))
  if (opt == "probit") return(list(link = "probit", nAGQ = 1L))
  list(link = "logit", nAGQ = as.integer(sub("agq", "", opt)))
}

clmm_fit <- function(name, d, fixed, random, opt, emm_specs) {
  o <- clmm_options(opt)
  d$rating <- factor(d$rating, ordered = TRUE)
  m <- clmm(as.formula(paste("rating ~", fixed, "+", random)), data = d, link = o$link, nAGQ = o$nAGQ)
  add(name, opt, "fit", "", "logLik", logLik(m))
  add(name, opt, "fit", "", "max_grad", max(abs(m$gradient)))
  co <- summary(m)$coefficients
  for (i in seq_len(nrow(co))) {
    for (q in c("Estimate", "Std. Error", "z value", "Pr(>|z|)")) add(name, opt, "coef", rownames(co)[i], q, co[i, q])
  }
  for (g in names(m$ST)) {
    add(name, opt, "varcorr", g, "variance", m$ST[[g]]^2)
    add(name, opt, "varcorr", g, "sd", m$ST[[g]])
  }
  # likelihood-ratio test of each term: drop its columns of the sum-coded model matrix, refit
  X <- model.matrix(as.formula(paste("~", fixed)), data = d)
  assign <- attr(X, "assign")
  terms_ <- attr(terms(as.formula(paste("~", fixed))), "term.labels")
  colnames(X) <- paste0("x", seq_len(ncol(X)) - 1)
  dd <- cbind(d, as.data.frame(X[, -1, drop = FALSE]))
  for (k in seq_along(terms_)) {
    keep <- colnames(X)[assign != 0 & assign != k]
    rhs <- if (length(keep)) paste(keep, collapse = " + ") else "1"
    m0 <- clmm(as.formula(paste("rating ~", rhs, "+", random)), data = dd, link = o$link, nAGQ = o$nAGQ)
    chisq <- 2 * (as.numeric(logLik(m)) - as.numeric(logLik(m0)))
    df <- sum(assign == k)
    add(name, opt, "lrt", terms_[k], "logLik0", logLik(m0))
    add(name, opt, "lrt", terms_[k], "chisq", chisq)
    add(name, opt, "lrt", terms_[k], "df", df)
    add(name, opt, "lrt", terms_[k], "p", pchisq(chisq, df, lower.tail = FALSE))
  }
  for (spec in emm_specs) {
    sp <- spec_parts(spec)
    e <- as.data.frame(emmeans(m, specs = c(sp$specs, "rating"), mode = "prob"))
    keys <- paste(spec, level_key(e, c(sp$specs, "rating")), sep = "|")
    for (i in seq_len(nrow(e))) {
      add(name, opt, "prob", keys[i], "prob", e$prob[i])
      add(name, opt, "prob", keys[i], "SE", e$SE[i])
    }
  }
}

designs <- read_designs()
for (r in seq_len(nrow(designs))) {
  ds <- designs[r, ]
  d <- read_design(ds$name)
  opts <- if (nchar(ds$options)) strsplit(ds$options, ";", fixed = TRUE)[[1]] else character(0)
  emm_specs <- strsplit(ds$emmeans, ";", fixed = TRUE)[[1]]
  if (ds$kind == "lmm") {
    lmm_fit(ds$name, d, ds$fixed, ds$random, TRUE, emm_specs)
    if ("ml" %in% opts) lmm_fit(ds$name, d, ds$fixed, ds$random, FALSE, emm_specs)
  } else {
    for (opt in opts) clmm_fit(ds$name, d, ds$fixed, ds$random, opt, emm_specs)
  }
}
write_rows("reference.csv")
