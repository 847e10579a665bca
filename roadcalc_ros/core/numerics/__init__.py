"""Numerical methods: the RADAU5-class DAE solver, control constraints, index analysis, RK4 stability limits."""
