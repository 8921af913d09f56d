"""Simulation: synthetic problems, two-arm scenarios, noise models, baselines, studies."""
