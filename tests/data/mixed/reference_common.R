# What make_reference.R and make_kr_reference.R share: where they read and write, the row writer, the design reader,
# and the lmerTest / emmeans tables of one LMM fit. Each script sources it after loading its packages and setting
# `here` (the scripts' folder) and emm_options(lmer.df = ...), which decides the emmeans df.
options(contrasts = c("contr.sum", "contr.poly"))

trailing <- commandArgs(trailingOnly = TRUE)
out_dir <- if (length(trailing) >= 1) trailing[1] else here

rows <- list()
add <- function(design, fit, table, key, quantity, value) {
  rows[[length(rows) + 1]] <<- data.frame(
    design = design, fit = fit, table = table, key = key, quantity = quantity,
    value = sprintf("%.15g", as.numeric(value)), stringsAsFactors = FALSE
  )
}

write_rows <- function(file) {
  out <- do.call(rbind, rows)
  write.csv(out, file.path(out_dir, file), row.names = FALSE)
  cat("wrote", nrow(out), "values to", file.path(out_dir, file), "\n")
}

read_design <- function(name) {
  d <- read.csv(file.path(here, paste0(name, ".csv")), stringsAsFactors = FALSE)
  for (col in setdiff(names(d), "rating")) d[[col]] <- factor(d[[col]])
  d
}

read_designs <- function() read.csv(file.path(here, "designs.csv"), stringsAsFactors = FALSE, na.strings = character(0))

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

# fixef (summary) and anova (type III) with lmerTest's ddf; returns the anova table
lmm_tests <- function(name, fit, m, ddf) {
  co <- summary(m, ddf = ddf)$coefficients
  for (i in seq_len(nrow(co))) {
    for (q in c("Estimate", "Std. Error", "df", "t value", "Pr(>|t|)")) add(name, fit, "fixef", rownames(co)[i], q, co[i, q])
  }
  a <- anova(m, type = 3, ddf = ddf)
  for (i in seq_len(nrow(a))) {
    for (q in c("Sum Sq", "Mean Sq", "NumDF", "DenDF", "F value", "Pr(>F)")) add(name, fit, "anova", rownames(a)[i], q, a[i, q])
  }
  a
}

# emmeans of each spec and their pairwise contrasts (Tukey and Holm)
lmm_emmeans <- function(name, fit, m, emm_specs) {
  for (spec in emm_specs) {
    sp <- spec_parts(spec)
    emm <- emmeans(m, specs = sp$specs, by = if (length(sp$by)) sp$by else NULL)
    e <- as.data.frame(emm)
    keys <- paste(spec, level_key(e, c(sp$specs, sp$by)), sep = "|")
    for (q in c("emmean", "SE", "df", "lower.CL", "upper.CL")) {
      for (i in seq_len(nrow(e))) add(name, fit, "emmeans", keys[i], q, e[[q]][i])
    }
    for (adj in c("tukey", "holm")) {
      pr <- as.data.frame(pairs(emm, adjust = adj))
      keys <- paste(spec, level_key(pr, sp$by), pr$contrast, sep = "|")
      for (i in seq_len(nrow(pr))) {
        if (adj == "tukey") {
          for (q in c("estimate", "SE", "df", "t.ratio")) add(name, fit, "contrast", keys[i], q, pr[[q]][i])
        }
        add(name, fit, "contrast", keys[i], paste0("p.", adj), pr$p.value[i])
      }
    }
  }
}
