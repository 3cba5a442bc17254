"""Checks against ground truth: force prediction (``predict``), estimation (``estimate``)."""
