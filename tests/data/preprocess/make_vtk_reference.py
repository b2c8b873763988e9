#!/usr/bin/python3
# Makes the VTK reference outputs that tests/unit/test_preprocess_vtk.cpp compares tvz against:
# vtkGradientFilter (VTK 9.1, Debian python3-vtk9) with vorticity and Q-criterion on a
# vtkRectilinearGrid, for an analytic velocity field on two 12x10x8 grids:
#   uniform    evenly spaced axes (VTK's stencil and tvz's agree inside; at the boundary VTK
#              uses a first-order one-sided difference, tvz a second-order one)
#   stretched  sinh/tanh-stretched axes like a channel mesh (VTK's stencil is first order on
#              non-uniform spacing, tvz's second order)
# Files per case (little-endian, x fastest):
#   <case>_coords.txt          three lines: x, y, z coordinates (%.17g)
#   <case>_velocity.f32        u v w interleaved, float32 (the input both tools read)
#   <case>_q_vtk.f32           VTK's Q-criterion, float32
#   <case>_vorticity_vtk.f32   VTK's vorticity vector, float32 (3 components)
#   <case>_q_exact.f64         analytic Q at the samples, float64
#   <case>_vorticity_exact.f64 analytic |curl u| at the samples, float64
# Re-run from anywhere with: /usr/bin/python3 tests/data/preprocess/make_vtk_reference.py
import os
import numpy as np
import vtk
from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

HERE = os.path.dirname(os.path.abspath(__file__))
NX, NY, NZ = 12, 10, 8


def velocity(x, y, z):
    u = np.sin(x) * np.cos(y) * (1 + 0.3 * z)
    v = -np.cos(x) * np.sin(y) + 0.2 * z * z
    w = 0.5 * np.sin(y + z) * x
    return u, v, w


def jacobian(x, y, z):
    # J[i][j] = du_i / dx_j of velocity() above.
    J = np.zeros(x.shape + (3, 3))
    J[..., 0, 0] = np.cos(x) * np.cos(y) * (1 + 0.3 * z)
    J[..., 0, 1] = -np.sin(x) * np.sin(y) * (1 + 0.3 * z)
    J[..., 0, 2] = 0.3 * np.sin(x) * np.cos(y)
    J[..., 1, 0] = np.sin(x) * np.sin(y)
    J[..., 1, 1] = -np.cos(x) * np.cos(y)
    J[..., 1, 2] = 0.4 * z
    J[..., 2, 0] = 0.5 * np.sin(y + z)
    J[..., 2, 1] = 0.5 * np.cos(y + z) * x
    J[..., 2, 2] = 0.5 * np.cos(y + z) * x
    return J


def axes(case):
    if case == "uniform":
        return np.linspace(0, 2.2, NX), np.linspace(-1, 1, NY), np.linspace(0, 1.4, NZ)
    s = np.linspace(-1, 1, NX)
    x = 1.1 + 1.1 * np.sinh(1.6 * s) / np.sinh(1.6)
    t = np.linspace(-1, 1, NY)
    y = np.tanh(1.8 * t) / np.tanh(1.8)  # clustered towards the walls y = ±1
    z = 1.4 * np.linspace(0, 1, NZ) ** 1.3
    return x, y, z


def make(case):
    xs, ys, zs = axes(case)
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")  # shape (nz, ny, nx): x fastest in memory
    u, v, w = velocity(X, Y, Z)
    vel = np.stack([u, v, w], axis=-1).astype(np.float32).reshape(-1, 3)

    grid = vtk.vtkRectilinearGrid()
    grid.SetDimensions(NX, NY, NZ)
    for setter, c in ((grid.SetXCoordinates, xs), (grid.SetYCoordinates, ys), (grid.SetZCoordinates, zs)):
        setter(numpy_to_vtk(np.ascontiguousarray(c, dtype=np.float64), deep=1))
    arr = numpy_to_vtk(vel, deep=1)
    arr.SetName("velocity")
    grid.GetPointData().AddArray(arr)

    f = vtk.vtkGradientFilter()
    f.SetInputData(grid)
    f.SetInputArrayToProcess(0, 0, 0, vtk.vtkDataObject.FIELD_ASSOCIATION_POINTS, "velocity")
    f.SetComputeVorticity(1)
    f.SetComputeQCriterion(1)
    f.SetVorticityArrayName("vorticity")
    f.SetQCriterionArrayName("q")
    f.Update()
    out = f.GetOutput().GetPointData()
    q_vtk = vtk_to_numpy(out.GetArray("q")).astype(np.float32)
    vort_vtk = vtk_to_numpy(out.GetArray("vorticity")).astype(np.float32)

    J = jacobian(X, Y, Z).reshape(-1, 3, 3)
    q_exact = -0.5 * np.einsum("nij,nji->n", J, J)
    om = np.stack([J[:, 2, 1] - J[:, 1, 2], J[:, 0, 2] - J[:, 2, 0], J[:, 1, 0] - J[:, 0, 1]], axis=-1)
    vort_exact = np.sqrt((om * om).sum(axis=-1))

    with open(os.path.join(HERE, case + "_coords.txt"), "w") as fh:
        for c in (xs, ys, zs):
            fh.write(" ".join("%.17g" % v for v in c) + "\n")
    vel.astype("<f4").tofile(os.path.join(HERE, case + "_velocity.f32"))
    q_vtk.astype("<f4").tofile(os.path.join(HERE, case + "_q_vtk.f32"))
    vort_vtk.astype("<f4").tofile(os.path.join(HERE, case + "_vorticity_vtk.f32"))
    q_exact.astype("<f8").tofile(os.path.join(HERE, case + "_q_exact.f64"))
    vort_exact.astype("<f8").tofile(os.path.join(HERE, case + "_vorticity_exact.f64"))
    rel = lambda a, b: np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b * b))
    print("%-9s VTK vs analytic: Q rms rel %.4f, |vorticity| rms rel %.4f"
          % (case, rel(q_vtk, q_exact), rel(np.linalg.norm(vort_vtk, axis=-1), vort_exact)))


if __name__ == "__main__":
    print("VTK", vtk.vtkVersion.GetVTKVersion())
    for case in ("uniform", "stretched"):
        make(case)
