"""Evaluations: decision accuracy, control adaptability, compute benchmarks, reports."""
