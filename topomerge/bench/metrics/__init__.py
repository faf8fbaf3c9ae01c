"""Metrics of the benchmarks: map quality (ConForM) and room segmentation scores."""
