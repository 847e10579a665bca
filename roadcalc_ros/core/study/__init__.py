"""The paper's invariance study (SS 3.2-3.3), its report and figures."""
