"""Dataset recipes shipped as package data: ``default.toml`` when ``pctp-sumo generate`` gets no
``--recipe``, the others by name (``--recipe long12s``; ``datasets/NAME.toml`` in the repository links
here)."""
