"""Results: SimulationResult for one plant, BatchResult for B, and their metrics."""
