"""Layer 4: the reinforcement learners behind one registry (:mod:`mavferry.learners.registry`)."""
