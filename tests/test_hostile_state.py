"""The state file (scenario/statefile.py) round-trips everything a checkpoint or an FMU state
holds, bit for bit, and refuses what it cannot store.  The hostile files -- code-carrying,
corrupt, foreign or mismatched checkpoints and FMU states, refused through the CLI and FMI with
nothing run and nothing changed -- are the class 1, 6 and 7 tables of tests/test_hostile_inputs.py."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robomould.scenario import statefile


# ------------------------------------------------------------------ round trips
def test_state_tree_round_trips_bit_for_bit():
    """Everything the states hold: arrays of every dtype, numpy scalars, Python ints of any
    size, floats with NaN/-0.0/inf bit patterns, tuples, bytes, None, dicts with int keys,
    and a numpy Generator's state (the DEM filling's rng_state)."""
    rng = np.random.default_rng(12345)
    rng.random(7)
    tree = {"dem": {"x": rng.random((5, 3)), "pj": np.arange(4, dtype=np.int64), "t": 0.1 + 0.2, "step": 3,
                    "forces_valid": True, "seed": 1, "rng_state": rng.bit_generator.state,
                    "flags": np.array([True, False]), "f32": np.float32(1.5), "n": np.int64(-2)},
            "specials": [math.nan, -0.0, math.inf, -math.inf, 5e-324, 2 ** 130],
            "lumped": (np.ones(3), np.zeros(3), True), "blob": bytes(range(256)), "none": None,
            "keys": {1: "a", (2, 3): "b", "$x": 1}}
    _, back = statefile.loads(statefile.dumps(tree, kind="t"), kind="t")

    def same(a, b):
        assert type(a) is type(b), (a, b)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        elif isinstance(a, np.generic):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
        elif isinstance(a, float):
            assert np.float64(a).tobytes() == np.float64(b).tobytes()
        elif isinstance(a, (list, tuple)):
            assert len(a) == len(b)
            for x, y in zip(a, b):
                same(x, y)
        elif isinstance(a, dict):
            assert list(a) == list(b)
            for k in a:
                same(a[k], b[k])
        else:
            assert a == b
    same(tree, back)
    g = np.random.default_rng()
    g.bit_generator.state = back["dem"]["rng_state"]
    assert g.random() == rng.random()
    with pytest.raises(TypeError, match="cannot store"):
        statefile.dumps({"x": object()}, kind="t")
    with pytest.raises(TypeError, match="objects cannot be stored"):
        statefile.dumps({"x": np.array([None], dtype=object)}, kind="t")
