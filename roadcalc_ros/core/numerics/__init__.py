"""Numerical methods (DAE solver, control constraints, index analysis, stability limits)."""
