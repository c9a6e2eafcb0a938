"""Studies over many missions: campaigns (grids and uncertainty samples on a local pool or a Dask
cluster, :mod:`~orbitgrasp.studies.campaign`) and gain tuning from a run's log
(:mod:`~orbitgrasp.studies.tune`)."""
