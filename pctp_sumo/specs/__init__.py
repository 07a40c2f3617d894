"""Sweep specs shipped as package data, run by name: ``pctp-sumo sweep smoke`` (``eval/NAME.toml`` in
the repository links here)."""
