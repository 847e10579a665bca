"""Models of the method: vehicle (system A), detailed tire, roads, tire surrogates (system B),
chassis sensors."""
