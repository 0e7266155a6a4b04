"""Control laws: pure functions of the tracking error (docs/model.md §3, docs/laws.md)."""

from robosmc._jit import jitable
from robosmc.control.ctc import CTCGains
from robosmc.control.gains import Gains, GainValue
from robosmc.control.laws import (
    LAW_NAMES,
    STATE_WIDTH,
    Law,
    LawError,
    default_gains,
    gains_class,
    law_names,
    register_law,
)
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
    "STATE_WIDTH",
    "CTCGains",
    "GainValue",
    "Gains",
    "Law",
    "LawError",
    "NTSMCGains",
    "SMCGains",
    "STISMCGains",
    "SuperTwistingGains",
    "SuperTwistingRun",
    "default_gains",
    "gains_class",
    "jitable",
    "law_names",
    "register_law",
    "simulate_supertwisting",
]
