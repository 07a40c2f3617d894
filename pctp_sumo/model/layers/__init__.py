"""Building blocks in plain PyTorch: Fourier embeddings, edge attention, MLP heads, radius graphs."""
