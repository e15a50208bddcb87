"""The mould's thermal engine: the heated wall as a thin shell per mesh face, the internal air and
the powder pool, and the polymer layer deposited where powder touches a wall above its tack
temperature (no FMI, no imports of other robomould packages)."""
