"""Route planners: the non-learning baselines and the learners (td0, dqn)."""
