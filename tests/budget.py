"""Hypothesis example counts relative to the loaded profile.

A test that asks for more (or fewer) examples than the profile's
``max_examples`` says so as a count under the default profile; under another
profile (``make test-fast`` loads ``fast``, see ``tests/conftest.py``) it gets
the same share of that profile's count.
"""

from __future__ import annotations

from hypothesis import settings

#: ``max_examples`` of the default profile.
DEFAULT_EXAMPLES = 40


def examples(default: int) -> int:
    """``default`` examples under the default profile, in proportion under the loaded one."""
    return max(1, round(default * settings.default.max_examples / DEFAULT_EXAMPLES))
