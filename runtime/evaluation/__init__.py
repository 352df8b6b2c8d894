"""Measuring: the fixed text-motion evaluator, metrics, the evaluation report,
trajectories, the decomposition benchmark and the speed bench.
"""
