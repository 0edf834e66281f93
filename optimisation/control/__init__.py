"""Feedback control on the potential: the grasping controller (thesis Algorithm 1) and the
variance-aware fingertip controller of Algorithm 3."""
