"""Reinforcement learning: hand-written DDPG and the RABBIT environment."""
