"""The configuration layer below the FMUs and the master: the scenario schema (schema.py, the
single source of every key, default, unit and range), scenario -> engine builders (build.py),
integer time (ticks.py), provenance and the HDF5 series format shared by every results file."""
