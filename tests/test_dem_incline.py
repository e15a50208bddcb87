"""A sphere on an inclined mesh plane (the floor of a box, gravity tilted by theta).

Below tan(theta) = 7/2 mu_pw it rolls without slipping at a = 5/7 g sin(theta); above, it slides
at a = g (sin(theta) - mu_pw cos(theta)).  With epsd2 rolling resistance (mu_r) it stays at rest
for tan(theta) < mu_r and rolls at a = 5/7 g (sin(theta) - mu_r cos(theta)) above.
"""
import math

import numpy as np
import pytest

from robomould.dem.geometry import box_mesh
from robomould.dem.params import DemParams
from robomould.dem.simulate import DemSim
from robomould.dem.state import DemState
from robomould.dem.walls import MeshWall

G = 9.81
MU_PW = 0.3


def _start_point(wall, y_options=(0.1, -0.1), x0=-0.25, x1=0.05):
    """A straight path along x on one floor triangle (the contact history is per triangle)."""
    floor = np.nonzero(wall.normals[:, 2] > 0.99)[0]
    for y in y_options:
        ids = []
        for xx in (x0, x1):
            for t in floor:
                a, b, c = wall.vertices[wall.faces[t]][:, :2]
                m = np.array([b - a, c - a]).T
                l1, l2 = np.linalg.solve(m, np.array([xx, y]) - a)
                if l1 >= 0 and l2 >= 0 and l1 + l2 <= 1:
                    ids.append(t)
        if len(ids) == 2 and ids[0] == ids[1]:
            return y
    raise AssertionError("no single-triangle path on the box floor")


def _roll(theta_deg, mu_r=0.0, T=0.25):
    th = math.radians(theta_deg)
    p = DemParams.from_material(gravity=(G * math.sin(th), 0.0, -G * math.cos(th)),
                                rolling_model="epsd2" if mu_r > 0 else "off", rolling_friction=mu_r)
    wall = MeshWall(box_mesh([0.6, 0.3, 0.2]), mu=MU_PW, name="box")
    y = _start_point(wall)
    R = p.radius
    st = DemState.from_particles([[-0.25, y, -0.1 + R - 2.2e-5]], R, p.density)
    sim = DemSim(p, [wall], st)
    ts, vs, ws = [], [], []
    for k in range(int(round(T / 0.01))):
        sim.advance(0.01)
        ts.append(sim.time)
        vs.append(sim.state.v[0, 0])
        ws.append(sim.state.omega[0, 1])
    ts, vs, ws = map(np.array, (ts, vs, ws))
    sel = ts >= 0.05
    a = np.polyfit(ts[sel], vs[sel], 1)[0]
    return a, vs, ws * R


@pytest.mark.parametrize("theta", [10.0, 25.0])
def test_rolls_without_slipping_below_critical_angle(theta):
    assert math.tan(math.radians(theta)) < 3.5 * MU_PW
    a, v, wr = _roll(theta)
    assert a == pytest.approx(5.0 / 7.0 * G * math.sin(math.radians(theta)), rel=0.01)
    assert np.allclose(wr[5:], v[5:], rtol=0.01, atol=1e-4)  # no slip: omega R = v


@pytest.mark.parametrize("theta", [50.0, 60.0])
def test_slides_above_critical_angle(theta):
    th = math.radians(theta)
    assert math.tan(th) > 3.5 * MU_PW
    a, v, wr = _roll(theta, T=0.15)
    assert a == pytest.approx(G * (math.sin(th) - MU_PW * math.cos(th)), rel=0.01)
    assert np.all(wr[3:] < v[3:])  # slipping: the contact point moves down the slope


def test_rolling_resistance_holds_below_its_angle_and_brakes_above():
    mu_r = 0.2
    _, v, _ = _roll(8.0, mu_r=mu_r, T=0.2)   # tan 8 deg = 0.14 < mu_r
    assert np.max(np.abs(v)) < 2e-3          # free rolling would reach 0.19 m/s
    th = math.radians(20.0)
    a, _, _ = _roll(20.0, mu_r=mu_r)
    assert a == pytest.approx(5.0 / 7.0 * G * (math.sin(th) - mu_r * math.cos(th)), rel=0.02)
