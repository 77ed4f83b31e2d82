"""Judging a controller: a fixed battery of cases and its scorecard (``hydro evaluate``), and a
map of the parameter space (``hydro sweep``), both on the compiled direct engine.

docs/analysis.md (Scorecard, Sweep) states the cases, metrics, thresholds and classes;
docs/controllers.md (Judging a controller) how to run them."""
