"""The report: offline recomputation, tracking, checks, plots and the HTML page."""
