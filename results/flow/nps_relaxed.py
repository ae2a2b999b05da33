"""The unperturbed tube of nps.py at (eps, h), before and after the profile's relaxation: the free
energy H + Sigma A, the area functional A, the phi = 0 contour's mean radius and the bulk phi on
the axis and at the wall (what the tension does to the diffuse profile; results/flow/README.md).

    ./run.sh exec python results/flow/nps_relaxed.py EPS H
"""
import importlib.util
import math
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("nps", HERE / "nps.py")
N = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(N)


def main():
    from mpi4py import MPI

    from dolfinx_pearl import compat
    from dolfinx_pearl.markers import TubeContourModes
    from dolfinx_pearl.simulation import Simulation
    eps, h = float(sys.argv[1]), float(sys.argv[2])
    sim = Simulation.from_scene(N.scene(h, 100.0, 0.0, eps=eps), MPI.COMM_SELF)
    m = sim.model
    m.set_initial(N.mode_shape([], N.AMPLITUDE, eps))
    sim.compute_initial_state()
    contour = TubeContourModes(m, N.R, N.LENGTH)
    bulk_points = np.array([[N.LENGTH / 2, 0.5, 0], [N.LENGTH / 2, N.WALL * N.R - 0.5, 0]])

    def report(tag):
        bulk = compat.evaluate_at_points(m.u.sub(0).collapse(), bulk_points)[:, 0]
        area = m.assemble(m.area_form)
        energy = m.helfrich_energy()
        print(f"eps={eps} h={h} {tag}: E={energy:.4f} A={area:.3f} (sharp 2 pi R L = "
              f"{2 * math.pi * N.R * N.LENGTH:.3f}) H = E - Sigma A = {energy - S_TENSION_R2 * area:.3f} "
              f"(sharp pi kappa L / R = {math.pi * N.LENGTH / N.R:.3f}) contour mean radius "
              f"{N.R + contour.amplitudes([0])[0] / 2:.5f} phi(axis)={bulk[0]:.6f} phi(wall)={bulk[1]:.6f}", flush=True)
    report("sampled")
    sim.relax(log=print)
    report("relaxed")


S_TENSION_R2 = N.S_TENSION / N.R ** 2  # Sigma (kappa = 1)

if __name__ == "__main__":
    sys.exit(main())
