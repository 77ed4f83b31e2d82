"""After a run: a bag read into arrays, the metrics, the report, plots and the paper's figures,
and replay (live republishing, offline redrive)."""
