"""Tire surrogates (system B): the protocol and one module per model."""
