"""Running a documentation page's Python block as a user would: a fresh interpreter."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def run_block(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a new Python process in ``cwd``; its output is captured as text."""
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
