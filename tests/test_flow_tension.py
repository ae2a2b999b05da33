"""A prescribed tension (model.tension) and tension-driven pearling with Stokes flow against the
sharp theory of Nelson, Powers & Seifert (1995) (dolfinx_pearl/tube_modes.py, docs/model.md).
results/flow/nps.py is the study (seven modes, the control, the stiffness, h and the diffusive
channel); this is one growing and one decaying mode on a coarse short tube."""
import math

import numpy as np

from dolfinx_pearl import tube_modes as T

R, S_TENSION, WALL = 5.0, 6.0, 5.0
LENGTH = math.pi * R / 0.3  # cos(n pi z / L): x = kR = 0.3 n


def test_the_sharp_theory_agrees_with_itself_and_its_limits():
    """Closed-form mobility against Tomotika's matching (two independent derivations); the
    threshold 3/2; the matching at a huge inner viscosity against Rayleigh's viscous thread."""
    from scipy import special
    for x in (0.1, 0.5, 1.2):
        assert abs(T.mobility(x) / T.mobility_matched(x) - 1) < 1e-9
        thread = 1e9 * T.mobility_matched(x, viscosity_ratio=1e9)
        assert abs(thread / (0.5 / (x * x * special.i0(x) ** 2 / special.i1(x) ** 2 - 1 - x * x)) - 1) < 1e-6
    assert T.energy_factor(0.0, T.THRESHOLD) == 0.0
    assert T.growth_rate(0.05, 1.4) < 0 < T.growth_rate(0.05, 1.6)
    assert abs(T.energy_factor(T.marginal(S_TENSION), S_TENSION)) < 1e-12
    # the wall only slows a mode (less room for the flow), most the long ones
    assert 0 < T.mobility_matched(0.1, WALL) < 0.9 * T.mobility(0.1)


def tube_run(amplitude, steps, dt):
    """The tube R = 5 (eps = 1, h = eps) seeded with modes n = 1 (x = 0.3) and 4 (x = 1.2):
    the phi = 0 contour's cosine amplitudes u_1, u_4 and the free energy H + Sigma A, every step."""
    from mpi4py import MPI

    from dolfinx_pearl import scenes
    from dolfinx_pearl.markers import TubeContourModes
    from dolfinx_pearl.simulation import Simulation
    p = scenes.resolve({
        "geometry": dict(shape="tube", cap=False, radius=R, length=LENGTH, domain_length=LENGTH,
                         domain_radius=WALL * R, fine_radius=R + 4),
        "mesh": dict(h=1.0, h_far=2.5),
        "model": dict(eps=1.0, tension=S_TENSION / R ** 2, flow="stokes", mobility=1.0),
        "time": dict(t_end=steps * dt, dt=dt, dt_max=dt, adaptive="fixed"),
        "output": dict(progress=False, pearls=False)})
    sim = Simulation.from_scene(p, MPI.COMM_SELF)
    model = sim.model
    wave = lambda z: sum(np.cos(n * math.pi * z / LENGTH) for n in MODES)
    model.set_initial(lambda x: np.tanh((x[1] - R - amplitude * wave(x[0])) / math.sqrt(2)))
    sim.compute_initial_state()
    sim.relax(log=lambda line: None)
    model.mobility.value = 1e-2  # the diffusive channel and the profile's lag: small (the study)
    contour = TubeContourModes(model, R, LENGTH)
    u, energies = [contour.amplitudes(MODES)], [model.helfrich_energy()]

    def record(info):
        u.append(contour.amplitudes(MODES))
        energies.append(model.helfrich_energy())
    sim.start_stepping(None).run(record)
    return np.array([[a[n] for n in MODES] for a in u]), np.array(energies)


MODES = (1, 4)


def test_a_tense_tube_grows_and_damps_its_modes_at_the_nps_rates():  # ~30 s of CPU
    """Sigma R^2 / kappa = 6: x = 0.3 grows, x = 1.2 (above x_c = 0.85) decays, at rates against
    NPS with the domain's free-slip wall at 5R (tube_modes.growth_rate).  The unperturbed tube
    on the same mesh is the control: the graded mesh's own spurious flow moves its contour at
    ~1.5e-4 per time unit (u_3 -0.062 by t = 400), as much as the modes themselves, and it is
    subtracted (linear superposition).  Rates (1 - u_k / u_{k+1}) / dt of backward Euler, the
    mean of the last two steps.  Measured here (h = eps = R/5, 3 steps of dt = 100): 1.19 x the
    sharp rate at x = 0.3 and 0.36 x at x = 1.2 (per step 0.48, 0.40, 0.32: not settled) -- the
    model's dispersion relation is not NPS's at this eps/R and h = eps (results/flow/README.md:
    its unstable band reaches x ~ 1.0 against x_c = 0.85; at h = eps/2 the growing modes come
    to 0.87-0.90 x NPS); the band is the measured value +- 0.05, a regression guard at h = eps.  The free energy H + Sigma A falls at every step."""
    dt = 100.0
    seeded, energies = tube_run(0.05, steps=3, dt=dt)
    control, _ = tube_run(0.0, steps=3, dt=dt)
    u = seeded - control
    rates = (1 - u[:-1] / u[1:]) / dt * R ** 3
    sharp = np.array([float(T.growth_rate(n * 0.3, S_TENSION, WALL)) for n in MODES])
    ratio = rates[-2:].mean(axis=0) / sharp
    print(f"rates {rates.tolist()}, sharp {sharp}, ratios {ratio}, energies {energies}, control {control.tolist()}")
    assert rates[-1][0] > 0 > rates[-1][1]
    assert abs(ratio[0] - GROWING) < 0.05 and abs(ratio[1] - DECAYING) < 0.05
    assert np.all(np.diff(energies) < 0)


GROWING, DECAYING = 1.19, 0.36  # measured (docstring)
