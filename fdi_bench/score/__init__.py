"""Scores against the truth: per-run scoring and the trade-off sweep's kernels (`scoring`), the
leaderboard metric registry (`metrics`), and the assembled `Results`."""
