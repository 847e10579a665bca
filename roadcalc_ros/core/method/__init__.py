"""The method of the paper: step 1 (system A), step 2 (surrogate inversion), system AB."""
