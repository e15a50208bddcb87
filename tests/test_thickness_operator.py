"""scenario.thickness's kernel map (a precomputed sparse operator) against a slow, obviously
correct reference: every face of the mesh cut into its n^2 equal sub-triangles (vertices on the
(i/n, j/n) lattice, n = ceil(longest edge / (sigma/3))), each sub-triangle's kernel weight
K(|centroid - p|) (K Gaussian, 0 beyond 3 sigma) times its area, summed face by face:
h(p) = sum_f rho_f I_f(p) / sum_f I_f(p), rho_f = value_f / A_f."""
import math
import warnings

import numpy as np
import pytest

from robomould.dem.geometry import liner_mesh
from robomould.scenario.thickness import (KernelMap, ThicknessResolutionWarning, kernel_average, ring_points,
                                          grid_points)


def brute_force(vertices, faces, values, positions, sigma):
    out = []
    for p in positions:
        num = den = 0.0
        for f, val in zip(faces, values):
            a, b, c = (np.asarray(vertices[i], float) for i in f)
            area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
            n = max(1, math.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c))
                                 / (sigma / 3.0)))
            node = lambda i, j: a + (i / n) * (b - a) + (j / n) * (c - a)  # noqa: E731
            tris = [(node(i, j), node(i + 1, j), node(i, j + 1)) for i in range(n) for j in range(n - i)]
            tris += [(node(i + 1, j), node(i + 1, j + 1), node(i, j + 1)) for i in range(n - 1)
                     for j in range(n - 1 - i)]
            integral = 0.0
            for t in tris:
                d = np.linalg.norm((t[0] + t[1] + t[2]) / 3.0 - p)
                if d <= 3.0 * sigma:
                    integral += math.exp(-0.5 * (d / sigma) ** 2) * area / n ** 2
            num += val / area * integral
            den += integral
        out.append(num / den)
    return np.array(out)


def mixed_liner(segments):
    """A liner with every third face cut in four: faces of two sizes, so the sub-triangle counts
    differ from face to face (a shared count would cancel out of the ratio)."""
    mesh = liner_mesh(0.16, 0.3, segments)
    return mesh.subdivide(face_index=np.arange(0, len(mesh.faces), 3))


@pytest.mark.parametrize("segments,sigma", [(12, 0.03), (24, 0.045)])
def test_kernel_map_equals_the_brute_force_sum(segments, sigma):
    mesh = mixed_liner(segments)
    tri = mesh.triangles
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    assert len(np.unique(np.ceil(longest / (sigma / 3.0)))) > 1
    rng = np.random.default_rng(segments)
    values = rng.uniform(0.0, 2.0, len(mesh.faces)) * mesh.area_faces
    pts = grid_points(0.3, n_angles=5, n_stations=2)
    pos = np.concatenate([pts.wall_positions(0.16), ring_points(4).wall_positions(0.16)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ThicknessResolutionWarning)
        got = kernel_average((mesh.vertices, mesh.faces), values, pos, sigma)
        op = KernelMap(mesh, pos, sigma)
    want = brute_force(mesh.vertices, mesh.faces, values, pos, sigma)
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    assert np.array_equal(op.apply(values), got)  # one operator: the function is its single application
    assert np.std(want) > 0.05 * np.mean(want)      # random values: the comparison is not of constants
