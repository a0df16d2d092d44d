"""morphlab: a psychophysics platform for studies of synthesized human motion.

Three jobs, one package:

- ``morphlab.stimuli``: motion data, morphing (Mezger, Ilg & Giese 2005), physical checks, rendering;
- ``morphlab.experiment``: the lab session (PsychoPy);
- ``morphlab.analysis``: repeated-measures and mixed ANOVAs of the responses;
- ``morphlab.data``: the public motion-capture datasets the study protocols use, by name (``morphlab data``).

The study files shipped with the package are in ``morphlab.protocols`` (see ``morphlab.resources``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("morphlab")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
