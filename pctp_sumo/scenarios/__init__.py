"""Scenario types in Argoverse 2 terms, and their export to the AV2 motion-forecasting layout."""
