"""Global region-of-interest policy (learned and classical) and its training; the global_policy node."""
