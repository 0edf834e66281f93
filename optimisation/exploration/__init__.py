"""Exploration: explorative grasp sequences (Algorithm 2) and single-fingertip exploration
(Algorithm 3)."""
