"""Durability campaigns (``roadcalc campaign``): many drives x many variants on Dask.

``spec`` reads the campaign YAML, ``cache`` is the content-addressed store on shared storage,
``tasks`` are the functions that run on the workers (inversion, system AB, validation), ``engine``
fans them out (in-process, a local cluster or an existing scheduler) and ``report`` writes
results.csv, summary.csv, report.md (heat map) and campaign.json. Uses io and core; no rclpy.
"""
