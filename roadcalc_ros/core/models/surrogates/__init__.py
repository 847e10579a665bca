"""Tire surrogates (system B of the paper): the interface of step 2 and system AB."""
