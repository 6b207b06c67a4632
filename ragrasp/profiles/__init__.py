"""The built-in run profiles as YAML data files (tiny, gai, demo, full), read by `ragrasp.config`.

Owns: data only, no code; every key is validated by `ragrasp.config.Profile` when a profile loads.
"""
