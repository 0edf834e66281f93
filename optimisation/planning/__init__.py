"""The batched grasp planner (thesis 5.5.3)."""
