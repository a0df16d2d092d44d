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
options(contrasts = c("contr.sum", "contr.poly"))
emm_options(lmer.df = "kenward-roger")

args <- commandArgs(trailingOnly = FALSE)
here <- dirname(normalizePath(sub("^--file=", "", args[grep("^--file=", args)])))
trailing <- commandArgs(trailingOnly = TRUE)
out_dir <- if (length(trailing) >= 1) trailing[1] else here

rows <- list()
add <- function(design, table, key, quantity, value) {
  rows[[length(rows) + 1]] <<- data.frame(
    design = design, fit = "kr", table = table, key = key, quantity = quantity,
    value = sprintf("%.15g", as.numeric(value)), stringsAsFactors = FALSE
  )
}

read_design <- function(name) {
  d <- read.csv(file.path(here, paste0(name, ".csv")), stringsAsFactors = FALSE)
  for (col in setdiff(names(d), "rating")) d[[col]] <- factor(d[[col]])
  d
}

# "a:b" -> cells of a and b; "a|b" -> a within each level of b
spec_parts <- function(spec) {
  parts <- strsplit(spec, "|", fixed = TRUE)[[1]]
  list(specs = strsplit(parts[1], ":", fixed = TRUE)[[1]],
       by = if (length(parts) > 1) strsplit(parts[2], ":", fixed = TRUE)[[1]] else character(0))
}

level_key <- function(df, factors) {
  if (length(factors) == 0) return(rep("", nrow(df)))
  apply(sapply(factors, function(f) paste0(f, "=", as.character(df[[f]]))), 1, paste, collapse = ",")
}

kr_fit <- function(name, d, fixed, random, emm_specs) {
  m <- lmer(as.formula(paste("rating ~", fixed, "+", random)), data = d, REML = TRUE)
  co <- summary(m, ddf = "Kenward-Roger")$coefficients
  for (i in seq_len(nrow(co))) {
    for (q in c("Estimate", "Std. Error", "df", "t value", "Pr(>|t|)")) add(name, "fixef", rownames(co)[i], q, co[i, q])
  }
  a <- anova(m, type = 3, ddf = "Kenward-Roger")
  for (i in seq_len(nrow(a))) {
    for (q in c("Sum Sq", "Mean Sq", "NumDF", "DenDF", "F value", "Pr(>F)")) add(name, "anova", rownames(a)[i], q, a[i, q])
  }
  hyp <- attr(a, "hypotheses")
  for (term in names(hyp)) {
    kr <- KRmodcomp(m, hyp[[term]])
    add(name, "kr", term, "F.scaling", getKR(kr, "F.scaling"))
    add(name, "kr", term, "FstatU", getKR(kr, "FstatU"))
  }
  for (spec in emm_specs) {
    sp <- spec_parts(spec)
    emm <- emmeans(m, specs = sp$specs, by = if (length(sp$by)) sp$by else NULL)
    e <- as.data.frame(emm)
    keys <- paste(spec, level_key(e, c(sp$specs, sp$by)), sep = "|")
    for (q in c("emmean", "SE", "df", "lower.CL", "upper.CL")) {
      for (i in seq_len(nrow(e))) add(name, "emmeans", keys[i], q, e[[q]][i])
    }
    for (adj in c("tukey", "holm")) {
      pr <- as.data.frame(pairs(emm, adjust = adj))
      keys <- paste(spec, level_key(pr, sp$by), pr$contrast, sep = "|")
      for (i in seq_len(nrow(pr))) {
        if (adj == "tukey") {
          for (q in c("estimate", "SE", "df", "t.ratio")) add(name, "contrast", keys[i], q, pr[[q]][i])
        }
        add(name, "contrast", keys[i], paste0("p.", adj), pr$p.value[i])
      }
    }
  }
}

designs <- read.csv(file.path(here, "designs.csv"), stringsAsFactors = FALSE, na.strings = character(0))
for (r in seq_len(nrow(designs))) {
  ds <- designs[r, ]
  if (ds$kind != "lmm") next
  kr_fit(ds$name, read_design(ds$name), ds$fixed, ds$random, strsplit(ds$emmeans, ";", fixed = TRUE)[[1]])
}
out <- do.call(rbind, rows)
write.csv(out, file.path(out_dir, "kr_reference.csv"), row.names = FALSE)
cat("wrote", nrow(out), "values to", file.path(out_dir, "kr_reference.csv"), "\n")
