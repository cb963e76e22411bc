"""Local next-best-view policy (learned and greedy) and its training; the local_policy node."""
