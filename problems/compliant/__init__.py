"""A compliant-surface landing problem: the README's non-PogoX example and a benchmark case."""
