"""The hidden-effect study: compare -> diagnose -> add -> recalibrate on synthetic data (warpdem study)."""
