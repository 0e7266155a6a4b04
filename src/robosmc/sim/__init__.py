"""Simulation: the sampled-data loop, its driver and its result."""

from robosmc.sim.result import SimResult
from robosmc.sim.simulate import simulate

__all__ = ["SimResult", "simulate"]
