"""ScanBot graph description, process launcher, in-process episode runner, bag record/replay, evaluation CLI."""
