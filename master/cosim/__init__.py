"""The generic co-simulation core: slaves, connections, coupling schemes, observers, the System."""
