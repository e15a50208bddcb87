"""The generic co-simulation core: slaves, connections, coupling schemes, intervals, the energy
monitor, observers and the System that runs them (docs/master.md).

    connections.py    Connection, PowerBond, Exchange (the one get / one set per slave)
    schemes.py        Scheme (the base that drives a step), Jacobi, GaussSeidel, Iterative, SCHEMES
    acceleration.py   accelerators of the iterative scheme by name (relaxation, aitken, iqn)
    energy.py         EnergyMonitor: the power bonds' per-step energy residual
    intervals.py      Fixed, Adaptive, PIController
    from_scenario.py  scheme_from_scenario: a scenario's [cosim] section -> (scheme, interval)
    system.py         System: slaves and connections, run(); slave.py, observers.py
"""
from robomould.master.cosim.acceleration import ACCELERATORS, Accelerator, register_accelerator
from robomould.master.cosim.connections import APPROXIMATIONS, Connection, PowerBond
from robomould.master.cosim.energy import EnergyMonitor
from robomould.master.cosim.from_scenario import SCENARIO_ALGORITHMS, scheme_from_scenario
from robomould.master.cosim.intervals import Adaptive, Fixed, PIController
from robomould.master.cosim.observers import HDF5Writer, MemoryObserver, Observer
from robomould.master.cosim.schemes import (SCHEMES, Advance, GaussSeidel, Inputs, Iterative, Jacobi, Scheme,
                                            StepStats, make_scheme, register_scheme)
from robomould.master.cosim.system import RunResult, System

__all__ = ["ACCELERATORS", "Accelerator", "register_accelerator", "APPROXIMATIONS", "Connection", "PowerBond",
           "EnergyMonitor", "SCENARIO_ALGORITHMS", "scheme_from_scenario", "Adaptive", "Fixed", "PIController",
           "HDF5Writer", "MemoryObserver", "Observer", "SCHEMES", "Advance", "GaussSeidel", "Inputs", "Iterative",
           "Jacobi", "Scheme", "StepStats", "make_scheme", "register_scheme", "RunResult", "System"]
