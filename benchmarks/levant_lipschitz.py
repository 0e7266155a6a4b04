"""Which L of Levant's differentiator keeps each law's loop, at which control rate.

The paper's four laws with Levant's dq estimate (docs/model.md §7) for
L = 1e2, 3e2, 1e3, 3e3, 1e4, 3e4, 1e5 rad/s³, at 10 kHz, 2 kHz, 1 kHz and 500 Hz control,
each with an ideal sensor and with a 2^16-count encoder, two samples of measurement delay
and the hardware study's friction set; the paper's 20 s from Table 2's start on the
trajectory, nominal masses. Prints, per law, rate and sensor, the larger joint's RMS error
with the exact dq and at each L (``DIV t``: diverged at t s): the measurements behind the
default L (docs/hardware.md, "Choosing a dq estimator").

Run: ``python benchmarks/levant_lipschitz.py [--t-final 20] [--threads 1]``
"""

from __future__ import annotations

import argparse

import numpy as np

import robosmc

LAWS = ("ctc", "smc", "ntsmc", "stismc")
LIPSCHITZ = (1e2, 3e2, 1e3, 3e3, 1e4, 3e4, 1e5)
RATES = {"10 kHz": 1, "2 kHz": 5, "1 kHz": 10, "500 Hz": 20}  # sim.control_every
FRICTION = {  # the hardware study's set (src/robosmc/experiments/study_hardware.toml)
    "friction.viscous": [0.5, 0.3],
    "friction.coulomb": [1.0, 0.6],
    "friction.breakaway": [1.5, 0.9],
    "friction.stribeck_velocity": 0.05,
}


def sweep(law: str, control_every: int, t_final: float, threads: int) -> list[str]:
    """One law at one rate: the table's cells, ideal sensor then the realistic one."""
    rows = [
        (real, est, L)
        for real in (False, True)
        for est, Ls in (("exact", (LIPSCHITZ[0],)), ("levant", LIPSCHITZ))
        for L in Ls
    ]
    base = robosmc.paper_scenario(law).replace(
        **{
            "sim.t_final": t_final,
            "initial.q0": [0.2, 2.0],
            "sim.control_every": control_every,
            **FRICTION,
        }
    )
    overrides = {
        "sensing.dq_estimator": np.array([r[1] for r in rows]),
        "sensing.levant_lipschitz": np.array([r[2] for r in rows]),
        "sensing.encoder_counts": np.array([65536 if r[0] else 0 for r in rows]),
        "sensing.delay": np.array([2 if r[0] else 0 for r in rows]),
        "friction.scale": np.array([1.0 if r[0] else 0.0 for r in rows]),
    }
    res = robosmc.simulate_batch(base, overrides, threads=threads, specialize=False)
    rms = np.asarray(res.metrics["rms"]).max(axis=1)
    diverged, t_stop = np.asarray(res.diverged), np.asarray(res.t_stop)
    return [
        f"DIV {t:.1f}" if d else f"{e:.2e}" for e, d, t in zip(rms, diverged, t_stop, strict=True)
    ]


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=20.0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    head = ["law", "rate", "sensor", "exact"] + [f"L={L:.0e}" for L in LIPSCHITZ]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    n = 1 + len(LIPSCHITZ)
    for law in LAWS:
        for rate, every in RATES.items():
            cells = sweep(law, every, args.t_final, args.threads)
            for k, sensor in enumerate(("ideal", "2^16, delay 2, friction")):
                print("| " + " | ".join([law, rate, sensor, *cells[k * n : (k + 1) * n]]) + " |")


if __name__ == "__main__":
    main()
