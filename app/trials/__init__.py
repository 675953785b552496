"""The trial loop and what runs and keeps trials: the 1 kHz loop, study protocols, the trial store, the workload model."""

TIME_LIMIT_MAX_S = 3600.0  # the longest time limit a trial takes (TrialSpec; the commands' --time-limit)
