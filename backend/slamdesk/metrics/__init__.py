"""Accuracy metrics against published benchmarks."""
