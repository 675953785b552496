"""The trial loop and what runs and keeps trials: the 1 kHz loop, study protocols, the trial store, the workload model."""
