"""Numerical methods: the RADAU5-class DAE solver, control constraints, index analysis."""
