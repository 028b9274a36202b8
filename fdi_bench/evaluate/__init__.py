"""Residual evaluation: turning a detector's scores into alarms (evaluators)."""
