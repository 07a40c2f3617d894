"""Decoders on the shared encoder: PCTP, QCNet-style, endpoint completion, one-shot MLP."""
