"""Layer 4: non-learning route planners and the extraction of a route from a policy."""
