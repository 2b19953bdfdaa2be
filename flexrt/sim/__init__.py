"""Offline closed-loop simulation with the drive's digital timing, metrics, Monte Carlo and stability check."""
