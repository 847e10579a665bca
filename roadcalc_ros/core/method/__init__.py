"""The two-step procedure (paper SS 3.1): step 1, step 2 and its use, system AB."""
