"""Learning models (completion network, object encoder, conditional flow, heads).

Kept import-free on purpose: import the sub-packages directly, e.g. ``ragrasp.models.flow``.
"""
