"""Studies made of many runs: sweeps, convergence, the GranuDrum and calibration (Dask)."""
