"""Motion file readers and writers (BVH, ASF/AMC, C3D): files in, morphlab.stimuli.core.motion types out.

Everything is normalised at load time to metres and Y up; each result's notes say what was converted.
"""

from morphlab.stimuli.io.asf_amc import AsfBone, AsfSkeleton, parse_amc, parse_asf, read_amc, read_asf
from morphlab.stimuli.io.bvh import format_bvh, parse_bvh, read_bvh, write_bvh
from morphlab.stimuli.io.c3d import read_c3d
from morphlab.stimuli.io.load import find_asf, load_motion

__all__ = [
    "AsfBone",
    "AsfSkeleton",
    "find_asf",
    "format_bvh",
    "load_motion",
    "parse_amc",
    "parse_asf",
    "parse_bvh",
    "read_amc",
    "read_asf",
    "read_bvh",
    "read_c3d",
    "write_bvh",
]
