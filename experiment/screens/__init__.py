"""What the participant sees: the window and its input (`ui`), text screens, the movie, the rating page.

Everything here imports PsychoPy; the rest of morphlab.experiment does not, so protocols, stimulus sets and
databases are checked before any window opens.
"""
