"""Control laws: pure functions of the tracking error (docs/model.md §3)."""

from robosmc.control.ctc import CTCGains
from robosmc.control.gains import Gains
from robosmc.control.laws import LAW_NAMES, default_gains, gains_class
from robosmc.control.ntsmc import NTSMCGains
from robosmc.control.smc import SMCGains
from robosmc.control.stismc import STISMCGains
from robosmc.control.supertwisting import (
    SuperTwistingGains,
    SuperTwistingRun,
    simulate_supertwisting,
)

__all__ = [
    "LAW_NAMES",
    "CTCGains",
    "Gains",
    "NTSMCGains",
    "SMCGains",
    "STISMCGains",
    "SuperTwistingGains",
    "SuperTwistingRun",
    "default_gains",
    "gains_class",
    "simulate_supertwisting",
]
