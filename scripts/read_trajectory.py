#!/usr/bin/env python3
"""Read a chute trajectory file (MCAP) with numpy and the official `mcap` package only.

    python3 scripts/read_trajectory.py FILE          # header and a summary of the frames
    python3 scripts/read_trajectory.py --json FILE   # a JSON digest (used by the Rust tests)

The reader is the Python package chute_formats (formats/python, `pip install
formats/python`); this script is its command line, and `from read_trajectory import read`
(scripts beside this one, cg/tests/python) is its `read(path)`. See
chute_formats/trajectory.py for what `read` returns.
"""

import os
import sys

# The package source of this checkout goes first on the path, ahead of an installed copy:
# the Rust tests that run this script must check the reader in the tree, not whichever
# version was last pip-installed, and the script then works without installing at all.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "formats", "python"))

from chute_formats.trajectory import digest, main, read, read_checkpoints  # noqa: E402

__all__ = ["digest", "main", "read", "read_checkpoints"]

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
