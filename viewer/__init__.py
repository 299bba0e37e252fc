"""The viser web viewer (live missions and recorded runs).

Not built yet: see issue 8.
"""
