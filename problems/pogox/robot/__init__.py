"""The 1-D PogoX robot: parameters (``params``), terrains, the MJCF model (``mjcf``), plants."""
