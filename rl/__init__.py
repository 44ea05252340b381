"""Layered reinforcement learning over the stepped scene (see the layered-learning issue)."""
