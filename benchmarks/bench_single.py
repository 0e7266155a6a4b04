"""Warm wall time of one 20 s paper run per controller, beside the plain-Python loop.

Run: ``python benchmarks/bench_single.py [--reference-t-final 2]`` (same as ``robosmc bench``).
"""

from __future__ import annotations

import sys

from robosmc.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
