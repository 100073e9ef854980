"""Simulation: the closed-loop core, references, disturbances, noise, scenarios."""
