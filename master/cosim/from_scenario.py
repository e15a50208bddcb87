"""The one mapping of a scenario's ``[cosim]`` section to a coupling scheme and interval.

``robomould run`` (master/job/run.py), its studies and scripts all couple through
:func:`scheme_from_scenario`.  Every value, given or not, comes from the scenario schema
(scenario/schema.py): no default lives here or in the scheme classes apart from the schema's.
The scenario's algorithm names are registered schemes with options fixed by the name
(:data:`SCENARIO_ALGORITHMS`).
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

from robomould.master.cosim.intervals import Adaptive, Fixed
from robomould.master.cosim.schemes import Scheme, make_scheme
from robomould.scenario.errors import UserError
from robomould.scenario.schema import SCHEMA

__all__ = ["SCENARIO_ALGORITHMS", "scheme_from_scenario"]

#: cosim.algorithm -> (registered scheme, its options from the [cosim] values and the two slave names)
SCENARIO_ALGORITHMS: dict[str, tuple[str, Callable[[dict, str, str], dict]]] = {
    "jacobi": ("jacobi", lambda c, robot, powder: {}),
    "gauss_seidel_robot_first": ("gauss_seidel", lambda c, robot, powder: {"order": [robot, powder]}),
    "gauss_seidel_powder_first": ("gauss_seidel", lambda c, robot, powder: {"order": [powder, robot]}),
    "iterative": ("iterative", lambda c, robot, powder: {"max_iterations": c["max_iterations"],
                                                         "rtol": c["iteration_rtol"],
                                                         "atol": c["iteration_atol"]}),
}


def _cosim_values(cosim) -> dict[str, Any]:
    """Every [cosim] key: the given values (validated by the schema) and the schema's defaults."""
    fields = SCHEMA["cosim"]
    given = cosim.as_dict() if hasattr(cosim, "as_dict") else dict(cosim)
    for k in given:
        if k not in fields:
            raise UserError(f"unknown scenario key cosim.{k}; keys of [cosim]: {', '.join(fields)}")
    # checked here, not only by the schema's choices: a name the schema lets through but no
    # scheme stands behind must not run as some other scheme
    name = given.get("algorithm", fields["algorithm"].default)
    if name not in SCENARIO_ALGORITHMS:
        raise UserError(f"cosim.algorithm = {name!r}: allowed {', '.join(SCENARIO_ALGORITHMS)}")
    return {k: f.validate(f"cosim.{k}", given.get(k, f.default)) for k, f in fields.items()}


def scheme_from_scenario(cosim: Mapping[str, Any] | Any, robot: str = "robot",
                         powder: str = "powder") -> tuple[Scheme, Fixed | Adaptive]:
    """(scheme, interval) for a scenario's ``[cosim]`` section (a Scenario section or a dict).

    ``algorithm``: jacobi -> Jacobi; gauss_seidel_robot_first -> GaussSeidel([robot, powder]);
    gauss_seidel_powder_first -> GaussSeidel([powder, robot]); iterative ->
    Iterative(max_iterations, iteration_rtol, iteration_atol); each with ``extrapolation``.
    ``adaptive = true`` gives Adaptive(coupling_interval_s, adaptive_tolerance_j,
    min/max_interval_s), else Fixed(coupling_interval_s).  ``robot``/``powder``: the System's
    names of the two slaves.  An unknown key or name is a UserError naming it.
    """
    c = _cosim_values(cosim)
    registered, options = SCENARIO_ALGORITHMS[c["algorithm"]]
    scheme = make_scheme(registered, extrapolation=c["extrapolation"], **options(c, robot, powder))
    h = c["coupling_interval_s"]
    if c["adaptive"]:
        interval = Adaptive(initial=h, tolerance=c["adaptive_tolerance_j"], h_min=c["min_interval_s"],
                            h_max=c["max_interval_s"])
    else:
        interval = Fixed(h)
    return scheme, interval
