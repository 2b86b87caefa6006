"""Dataset generation (SCvx solves of Table 2 draws), resume, loading; local and Dask executors."""
