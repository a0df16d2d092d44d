"""morphlab.stimuli.render: movies of motions, and stimulus sets built from a protocol.

Nothing in the numeric core imports this package; OpenGL (pyrender) is loaded only when a frame is drawn,
for the platform the settings name (render/platform.py). One module per job: ``settings`` (rendering
parameters), ``figure`` (avatar and point-light parts, numpy), ``camera``, ``renderer`` (pyrender offscreen),
``movie`` (one motion to one mp4 or PNG folder), ``protocol`` (a stimulus-set protocol), ``build`` (the
set, its manifest, parallel and distributed builds), ``preview`` (contact sheets).
"""
