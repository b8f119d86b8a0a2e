"""Adaptive geometric flight controller of a ufo platform (paper Section V)."""
