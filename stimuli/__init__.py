"""morphlab.stimuli: motion data, morphing, physical checks; the stimulus generator.

The flow, one subpackage per stage: ``core`` (motion types, forward kinematics, rotations, the flat
trajectory, resampling), ``io`` (BVH, ASF/AMC, C3D), ``morph`` (segmentation, space-time correspondence,
the morph model, the five methods), ``physics`` (body model, ZMP, contacts, artifact metrics, validation).

The names below load lazily, so importing this package costs nothing until one is used.

Examples
--------
>>> import morphlab.stimuli as ms
>>> walk, limp = ms.builtin_prototypes().values()
>>> model = ms.build_model([walk, limp], [ms.gait_cycles(walk), ms.gait_cycles(limp)])
>>> half = ms.synthesize(model, "hstmm-constant", [0.5, 0.5])
>>> half.skeleton.n_joints == walk.skeleton.n_joints
True
>>> ms.morph_prototypes("pca", [walk, limp], None, [0.5, 0.5]).fps  # build_model and synthesize in one call
120.0
"""

from morphlab._lazy import lazy_api

_EXPORTS = {
    # core
    "Skeleton": ".core.motion",
    "Motion": ".core.motion",
    "MarkerMotion": ".core.motion",
    "Pose": ".core.motion",
    "forward_kinematics": ".core.motion",
    "resample_fps": ".core.ops",
    "trim": ".core.ops",
    "to_trajectory": ".core.trajectory",
    "from_trajectory": ".core.trajectory",
    "find_roles": ".core.joint_roles",
    # io
    "load_motion": ".io.load",
    "read_bvh": ".io.bvh",
    "write_bvh": ".io.bvh",
    "read_asf": ".io.asf_amc",
    "read_amc": ".io.asf_amc",
    "read_c3d": ".io.c3d",
    # the built-in example
    "builtin_prototypes": ".example",
    "gait_cycles": ".example",
    # morph
    "Segmentation": ".morph.segmentation",
    "key_events": ".morph.segmentation",
    "segment_like": ".morph.segmentation",
    "read_segmentation": ".morph.segmentation_file",
    "Correspondence": ".morph.correspondence",
    "correspond": ".morph.correspondence",
    "Schedule": ".morph.schedule",
    "constant": ".morph.schedule",
    "per_primitive": ".morph.schedule",
    "ramp": ".morph.schedule",
    "piecewise": ".morph.schedule",
    "MorphModel": ".morph.model",
    "build_model": ".morph.model",
    "METHODS": ".morph.methods",
    "synthesize": ".morph.methods",
    "morph_prototypes": ".morph.methods",
    "foot_skate_cleanup": ".morph.cleanup",
    "MorphJob": ".morph.protocol",
    "read_morph_protocol": ".morph.protocol",
    "run_job": ".morph.protocol",
    # physics
    "BodyModel": ".physics.body_model",
    "body_model": ".physics.body_model",
    "zero_moment_point": ".physics.zmp",
    "detect_contacts": ".physics.contacts",
    "Validation": ".physics.validate",
    "validate": ".physics.validate",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_api(__name__, _EXPORTS)
