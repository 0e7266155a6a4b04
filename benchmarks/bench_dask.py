"""A Monte Carlo study on Dask beside the same work on the batched engine in one process.

The figure: 10,000 samples of the paper's 20 s run with the proposed law (ST-ISMC),
uncertain mass, disturbance amplitude and frequency, measurement noise and initial state::

    python benchmarks/bench_dask.py                       # 10,000 × 20 s (minutes per path)
    python benchmarks/bench_dask.py --samples 400 --t-final 2   # a quick look

Both paths run the same rows and must give identical metrics (checked). The Dask path is
``robosmc.studies.run.run_study`` on a LocalCluster of ``--workers`` single-threaded
worker processes, timed from the call (cluster start, chunking, Parquet writes included);
the direct path builds the same scenarios and calls ``simulate_batch(threads=--workers)``
once. Target: the Dask path costs at most 15 % more.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

from robosmc.sim.simulate import simulate_batch
from robosmc.studies.run import run_study
from robosmc.studies.spec import study_from_dict
from robosmc.studies.store import ChunkStore, column_array


def build_study(samples: int, t_final: float):
    """The benchmark's study: examples/study_mc.toml's factors, the proposed law only."""
    return study_from_dict(
        {
            "study": {"name": "bench-dask", "controllers": ["stismc"], "seed": 2024},
            "base": {"sim": {"t_final": t_final}},
            "random": {
                "samples": samples,
                "mass_scale": {"low": 0.8, "high": 1.25},
                "disturbance.amplitude_scale": {"low": 0.5, "high": 2.0},
                "disturbance.frequency_scale": {"low": 0.8, "high": 1.25, "log": True},
                "noise.q_std": {"low": 0.0, "high": 2e-4},
                "noise.dq_std": {"low": 0.0, "high": 2e-3},
                "q0_offset": {"std": 0.05},
            },
        }
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=10_000, help="Monte Carlo samples")
    p.add_argument("--t-final", type=float, default=20.0, help="horizon of each run [s]")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="cores to use")
    p.add_argument("--chunk-size", type=int, default=None, help="rows per Dask task")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = p.parse_args(argv)

    spec = build_study(args.samples, args.t_final)
    steps = spec.base.sim.n_steps
    simulate_batch([spec.sample_scenario(0)], threads=1)  # compile / load the kernels first

    tic = time.perf_counter()
    scenarios = [spec.sample_scenario(r) for r in range(spec.n_rows)]
    t_build = time.perf_counter() - tic
    direct = simulate_batch(scenarios, threads=args.workers)
    t_direct = time.perf_counter() - tic
    print(f"direct: {t_direct:.1f} s", file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory(prefix="bench-dask-") as tmp:
        tic = time.perf_counter()
        sweep = run_study(
            spec,
            tmp,
            workers=args.workers,
            chunk_size=args.chunk_size,
            report=False,
            progress=True,
        )
        t_dask = time.perf_counter() - tic
        table = ChunkStore(tmp, spec).load()
        same = all(
            np.array_equal(
                column_array(table, f"{m}_j{j + 1}"), direct.metrics[m][:, j], equal_nan=True
            )
            for m in direct.metrics
            for j in range(2)
        )

    ratio = t_dask / t_direct
    result = {
        "samples": spec.n_rows,
        "t_final_s": args.t_final,
        "steps_per_run": steps,
        "workers": args.workers,
        "chunk_size": sweep.chunk_size,
        "direct_s": t_direct,
        "direct_build_s": t_build,
        "dask_s": t_dask,
        "dask_compute_s": sweep.compute_s,
        "ratio": ratio,
        "identical": same,
        "diverged": int(direct.diverged.sum()),
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        ns = 1e9 / (spec.n_rows * steps)
        print(
            f"Monte Carlo: {spec.n_rows} samples × {args.t_final:g} s ({steps} steps), "
            f"stismc, {args.workers} cores"
        )
        print(f"{'path':<44} {'wall [s]':>10} {'ns/step·core':>14}")
        print(
            f"{f'simulate_batch(threads={args.workers}), one process':<44} "
            f"{t_direct:>10.1f} {t_direct * args.workers * ns:>14.0f}"
        )
        print(
            f"{f'robosmc sweep: LocalCluster, {args.workers} workers':<44} "
            f"{t_dask:>10.1f} {t_dask * args.workers * ns:>14.0f}"
        )
        print(
            f"Dask / direct = {ratio:.3f} ({100 * (ratio - 1):+.1f} %; target <= +15 %); "
            f"chunks of {sweep.chunk_size}; compute only {sweep.compute_s:.1f} s; "
            f"results identical: {same}"
        )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
