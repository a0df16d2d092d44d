"""Public motion-capture data by name: the registry of the datasets the study protocols use and their download.

``morphlab data list`` and ``morphlab data fetch NAME... [--dest DIR] [--accept-terms]`` (see ``cli``); the
registry (``registry.toml``) gives each file's URL at a pinned commit and its SHA-256, ``fetch`` downloads and
verifies them, and ``mocap:<dataset>/<file>`` paths (``morphlab.resources``) find them in the download folder.
"""
