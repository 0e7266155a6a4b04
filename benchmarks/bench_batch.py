"""Batched engine vs single runs in a loop vs numpy, in one run.

Run: ``python benchmarks/bench_batch.py [--batch 1024] [--threads 2] [--json]``
(the same as ``robosmc bench --batch 1024``).
"""

from __future__ import annotations

import sys

from robosmc.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--batch" not in args:
        args = ["--batch", "1024", *args]
    sys.exit(main(["bench", *args]))
