"""Multibody model of the FANUC R-2000iA/165F carrying the mould (no FMI imports here).

numba's cache of the robot kernels is keyed on all of robot/'s sources (robomould.jitcache): a
kernel in simulate.py that inlines one of dynamics.py is recompiled when dynamics.py changes.
"""
from robomould.jitcache import install as _install_kernel_cache

_install_kernel_cache(__file__)
