"""Diagnostics: measurements of the learned parts that may read the demos' hidden behaviour labels
(no learner does); each writes its figures into the run folder."""
