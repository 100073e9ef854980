"""Studies built on the simulator: controller comparisons, Monte Carlo, plant uncertainty."""
