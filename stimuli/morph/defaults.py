"""Defaults of the morphing engine in one place: the methods, the command line and the protocol read them here.

Nothing in this module imports the numeric stack, so the command line can show them in its help cheaply.
Why each value was chosen is said where it is used (morph.model, morph.methods, morph.correspondence,
morph.cleanup).
"""

from __future__ import annotations

METHOD_NAMES = ("hstmm-constant", "hstmm-constant-notw", "hstmm-continuous", "hstmm-continuous-notw", "pca")
DEFAULT_METHOD = "hstmm-continuous"
DEFAULT_STEPS = 200  # correspondence samples per primitive (the paper's)
PCA_VARIANCE = 0.99  # share of the posture variance the PCA method keeps by default

# correspondence (eq. 1-2)
DEFAULT_LAMBDA = 1.0  # [x]² per (segment duration)²
DEFAULT_SUBSTEPS = 2  # reference grid refinement of the DP: warp resolution 1/2 sample, slope >= 1/2
DEFAULT_MAX_SLOPE = 2.0  # largest local tempo ratio the warp can express
DEFAULT_SMOOTH = 0.01  # Gaussian sigma of the warp smoothing, fraction of the segment (2 of 200 samples)
DEFAULT_ITERATIONS = 3  # refinements of the space-time average reference
DEFAULT_REFERENCE = "average"  # "average" (the iterated space-time average) or a prototype index
DEFAULT_CONTACT_WEIGHT = 0.3  # weight of the foot-contact columns in the DP cost (0 = the paper's pure eq. 2)
DEFAULT_CONTACT_EVENTS = True  # DP paths pass through matched foot-contact events
MISALIGNMENT_WARNING = 0.1  # share of a primitive: matched contact events further apart warn

# combination
COMBINATIONS = ("corresponding", "eq4")
DEFAULT_COMBINATION = "corresponding"  # every column of each prototype at its corresponding time
INTEGRATE_GROUPS = ("root_horizontal", "root_height", "heading", "joints")
PAPER_LITERAL = "paper-literal"  # integrate every column: eq. 8 as printed (with eq. 7's derivative fixed)
DEFAULT_INTEGRATE = ("root_horizontal", "heading")

# foot-skate cleanup (off by default so that the study's methods stay comparable)
DEFAULT_CLEANUP = False
CLEANUP_BLEND_S = 0.08  # s over which a pinned foot's correction fades in and out
CLEANUP_ROOT = True  # the cleanup moves the root where a pinned foot is beyond the leg's reach (Kovar et al. 2002)
CLEANUP_PASSES = 2  # runs of the cleanup (contacts are detected again after each)
