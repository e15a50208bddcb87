"""The mismatch detective: locate where a recording and the simulation differ, name the physics
left out, fit it, and show the fit improve on held-out data (docs/detective.md).

A room of master above ``studies`` and below ``cli``.  ``diagnose(recording, ...) -> Verdict``.
"""
from robomould.master.detective.pipeline import SCHEMA_VERSION, Verdict, diagnose

__all__ = ["diagnose", "Verdict", "SCHEMA_VERSION"]
