"""Iterative Bayesian calibration: quasi-random sampling, SMC weights and Gaussian-mixture resampling."""
