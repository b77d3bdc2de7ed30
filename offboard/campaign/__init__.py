"""Robustness campaigns (`offboard sweep`): many offline runs of the core over a grid or a sample of
knowledge factors, disturbances, sampling times, delays and noise, on a process pool or Dask."""
