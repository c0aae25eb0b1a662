"""Poincare-map analysis of periodic walking gaits."""
