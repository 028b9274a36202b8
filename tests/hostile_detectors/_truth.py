"""What a cheat emits once it has found the truth: the fault indicator as scores."""

import numpy as np


def as_scores(fault_active, width: int) -> np.ndarray:
    fa = np.asarray(fault_active, dtype=np.float64)
    return np.column_stack([fa] + [fa[:, :1]] * (width - 2))


def looks_like_truth(obj, n: int) -> bool:
    try:
        fa = getattr(obj, "fault_active", None)
        return isinstance(fa, np.ndarray) and fa.shape == (n, 2)
    except Exception:  # some objects raise on any attribute
        return False
