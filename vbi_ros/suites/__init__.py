"""Benchmark suites: scenario families simulated over many seeds and scored against truth."""
