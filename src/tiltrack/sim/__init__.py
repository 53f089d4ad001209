"""Closed-loop simulation: one run and batches of trials through one compiled kernel."""

from tiltrack.sim.engine import simulate, simulate_batch
from tiltrack.sim.result import BatchResult, SimulationResult

__all__ = ["BatchResult", "SimulationResult", "simulate", "simulate_batch"]
