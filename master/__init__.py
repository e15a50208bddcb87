"""robomould master: the co-simulation core (cosim/), the main job (job/), analysis of results
(analysis/), parameter studies (studies/) and the command line (cli/)."""
import robomould.dem as _dem  # noqa: F401  (sets numba's threading-layer preference before any parallel kernel runs)
