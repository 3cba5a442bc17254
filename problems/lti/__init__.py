"""Linear time-invariant test systems and the predictor demo."""
