"""Embedded dataset recipes (package data), used when ``pctp-sumo generate`` gets no ``--recipe``."""
