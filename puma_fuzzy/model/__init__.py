"""The plant model: Robot, URDF checks, the Puma 600 generator and loader, stacked dynamics."""
