"""Learning code of the workbench: the multi-modal flow-matching policy, its observation
encoders and normalisation, generic checkpoints, and (from other modules) the critic,
in-sample planning and baselines."""
