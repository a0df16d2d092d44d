"""Study files shipped with morphlab (TOML), read through ``morphlab.resources.protocol_file``."""
