"""morphlab.experiment: the lab session (PsychoPy) that shows a built stimulus set and records the answers."""
