"""A plugin law in the SIMD lanes beside the built-in law of the same arithmetic, in one run.

Run: ``python benchmarks/plugin_law.py [--batch 256] [--t-final 2] [--repeat 5] [--threads 2]``

The paper's SMC written as a plugin (``tests/_plugin_smc.py``, the law ``docs/laws.md``
shows, which the tests hold equal to the built-in SMC bit for bit) and the built-in SMC run
the same batch (the paper's arm, random true masses ±20 %, metrics only, in SIMD lanes),
alternated within each repetition after one warm-up call each (the compilation, or the
load from the cache). Prints the best time of each, in scenario-steps per second, the ratio
plugin / built-in (target: within 1.2), and whether the two batches' metrics are equal.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import robosmc
from robosmc.config import with_controller

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import _plugin_smc  # the plugin law registers itself when imported


def _batch(base: robosmc.Scenario, batch: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    return {
        "robot.m1": base.robot.m1 * rng.uniform(0.8, 1.2, batch),
        "robot.m2": base.robot.m2 * rng.uniform(0.8, 1.2, batch),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--t-final", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)

    builtin = robosmc.paper_scenario("smc").replace(**{"sim.t_final": args.t_final})
    plugin = with_controller(builtin, "smc_plugin", _plugin_smc.SMCPluginGains())
    over = _batch(builtin, args.batch)
    runs = {"built-in smc": builtin, "plugin smc": plugin}
    best = dict.fromkeys(runs, np.inf)
    metrics = {}
    for name, sc in runs.items():  # the compilation (or the cache's load), not timed
        metrics[name] = robosmc.simulate_batch(sc, over, threads=args.threads).metrics
    for _ in range(args.repeat):
        for name, sc in runs.items():
            start = time.perf_counter()
            robosmc.simulate_batch(sc, over, threads=args.threads)
            best[name] = min(best[name], time.perf_counter() - start)
    steps = args.batch * round(args.t_final / builtin.sim.dt)
    for name, t in best.items():
        print(f"{name:14s} {t * 1e3:9.1f} ms  {steps / t / 1e6:8.2f} M scenario-steps/s")
    ratio = best["plugin smc"] / best["built-in smc"]
    print(f"plugin / built-in: {ratio:.3f} (best of {args.repeat}; target <= 1.2)")
    a, b = metrics["built-in smc"], metrics["plugin smc"]
    same = a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    print(f"metrics equal bit for bit: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
