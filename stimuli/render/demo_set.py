"""The demo's stimulus set: the built-in locomotion protocol, built beside the demo's BVH files at a small size."""

from __future__ import annotations

from pathlib import Path

from morphlab.output import RunFolder
from morphlab.resources import protocol_file

PROTOCOL = "stimuli_locomotion_builtin.toml"
SEGMENTATIONS = ("segmentation/builtin_walk_cycle.toml", "segmentation/builtin_limp_cycle.toml")
DEMO_SIZE = {"width": 320, "height": 240}


def build_demo_set(folder: RunFolder, name: str = "stimuli") -> tuple[dict, Path]:
    """Build the built-in locomotion set into ``folder``/``name`` from the demo's motions/loco_*.bvh.

    The protocol names its inputs relative to itself, so it and its segmentation files are copied into the
    demo's folder first. Returns the manifest and the contact sheet's path (``name``/contact_sheet.png).
    """
    from morphlab.stimuli.render.build import build_set
    from morphlab.stimuli.render.preview import contact_sheet

    for file in (PROTOCOL, *SEGMENTATIONS):
        folder.write_text(file, protocol_file(file).read_text(encoding="utf-8"))
    manifest = build_set(folder.folder / PROTOCOL, folder.folder / name, overrides=DEMO_SIZE, progress=False)
    sheet = contact_sheet(folder.folder / name)
    folder.adopt(name)
    return manifest, sheet
