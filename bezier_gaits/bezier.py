"""Bezier polynomials (placeholder, being written)."""
