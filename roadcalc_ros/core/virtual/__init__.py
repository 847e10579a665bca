"""Virtual measurement: the detailed model that stands in for a test drive."""
