"""The Monte-Carlo sweep of the paper's evaluation: a grid of headless runs on a Dask cluster.

:mod:`.grid` defines the grid and its cells, :mod:`.cell` runs one cell, :mod:`.store` keeps each
finished cell on disk at once and builds the tables, :mod:`.cluster` gets the Dask client and
:mod:`.runner` ties them together (resumable: a restart runs only the missing cells).
:mod:`.analysis` checks the paper's claims on the runs table, :mod:`.recovery` measures what a
degradation costs and how much of it each strategy wins back, :mod:`.plots` draws the figures.
"""
