"""The cuelab test suite: one folder per package, one subfolder per subpackage."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
"""The repository's root folder (the working directory of test subprocesses)."""
