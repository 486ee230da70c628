"""Study reports: Table I (table), over seeds (over_seeds), the paper's figures (figures) and
the smoothness trade-off of a kappa_m sweep (tradeoff)."""
