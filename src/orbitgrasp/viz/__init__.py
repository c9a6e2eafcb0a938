"""What a user sees of a run or a campaign: the paper's figures (Figs. 5 to 7), the 3-D replay,
the snapshot stills and the one-page report. Everything here reads the files a run wrote
(log.parquet, metrics.json, scenario.toml) through :mod:`orbitgrasp.analysis.logio`."""
