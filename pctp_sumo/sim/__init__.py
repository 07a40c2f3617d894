"""SUMO side of generation: networks, demand, one libsumo simulation per run, the run pool."""
