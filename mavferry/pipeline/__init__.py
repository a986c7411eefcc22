"""Layer 7: validate, run, report and plots: the jobs the CLI calls."""
