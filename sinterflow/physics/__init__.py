"""Sintering physics: analytic neck-growth laws and the numpy contact law (SI units)."""
