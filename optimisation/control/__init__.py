"""Feedback control on the potential (thesis Algorithm 1)."""
