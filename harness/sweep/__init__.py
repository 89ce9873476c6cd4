"""``pipe-cosim sweep``: grids and Monte Carlo samples of full co-simulations on Dask, and stability maps."""
