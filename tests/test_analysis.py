"""Tests for dolfinx_pearl.analysis on synthetic phase fields with known pearls.

phi = tanh(d / (sqrt(2) eps)) with d a signed distance (spheres, capsules) or simply
d = r - r_target(z) (profiles given as functions), on a structured triangulated grid and on the
same grid with jittered interior vertices (an unstructured triangulation).
"""
import json
import math
import time

import numpy as np
import pytest

from dolfinx_pearl import analysis as an

H = 0.05                     # mesh spacing of the test grids
EPS = 0.05                   # interface width
L, RD = 13.5, 2.5            # domain [0, L] x [0, RD]
Z_TIP = 12.0


# ----------------------------------------------------------------- synthetic meshes/fields
def grid_mesh(jitter=0.0, h=H, length=L, radius=RD, seed=0):
    """Structured grid split into triangles; interior vertices moved by up to jitter*h."""
    nz, nr = int(round(length / h)) + 1, int(round(radius / h)) + 1
    zz, rr = np.meshgrid(np.linspace(0, length, nz), np.linspace(0, radius, nr))
    pts = np.column_stack([zz.ravel(), rr.ravel()])
    v = (np.arange(nr - 1)[:, None] * nz + np.arange(nz - 1)[None, :]).ravel()
    cells = np.concatenate([np.column_stack([v, v + 1, v + nz + 1]),
                            np.column_stack([v, v + nz + 1, v + nz])])
    if jitter:
        rng = np.random.default_rng(seed)
        inner = ((pts[:, 0] > 0) & (pts[:, 0] < length) & (pts[:, 1] > 0) & (pts[:, 1] < radius))
        pts[inner] += rng.uniform(-jitter * h, jitter * h, (inner.sum(), 2))
    return pts, cells


MESHES = {"structured": dict(jitter=0.0), "unstructured": dict(jitter=0.3)}


def field(d):
    return np.tanh(d / (math.sqrt(2.0) * EPS))


def sphere(p, c, R):
    return np.hypot(p[:, 0] - c, p[:, 1]) - R


def capsule(p, z_end, r0):
    """Tube of radius r0 from z = -inf to a hemispherical cap centred at z_end."""
    return np.hypot(np.maximum(p[:, 0] - z_end, 0.0), p[:, 1]) - r0


def profile_field(p, r_target):
    """phi from a target profile r_target(z) (negative r_target: no tube there)."""
    return field(p[:, 1] - r_target(p[:, 0]))


def tube_phi(p, r0=1.0):
    return field(capsule(p, Z_TIP - r0, r0))


# Three overlapping spheres at the tip on a tube of radius 1 (tip pearl largest).
CHAIN_C = [Z_TIP - 1.5, Z_TIP - 1.5 - 2.4, Z_TIP - 1.5 - 4.8]
CHAIN_R = [1.5, 1.4, 1.3]


def chain_phi(p):
    d = np.minimum.reduce([sphere(p, c, R) for c, R in zip(CHAIN_C, CHAIN_R)]
                          + [capsule(p, CHAIN_C[-1], 1.0)])
    return field(d)


def chain_necks():
    """Exact necks (z, r, slope of r(z) there) where consecutive spheres intersect."""
    out = []
    for (c1, R1), (c2, R2) in zip(zip(CHAIN_C, CHAIN_R), zip(CHAIN_C[1:], CHAIN_R[1:])):
        s = c1 - c2
        a = (s * s + R1 * R1 - R2 * R2) / (2 * s)
        rn = math.sqrt(R1 * R1 - a * a)
        out.append((c1 - a, rn, a / rn))
    return out


def sine_chain(r0=1.0, amp=0.35, lam=2.5, k=3, zs=3.0):
    """Tube r0, then r0 + amp sin(...) with k crests, back to r0 after the last crest,
    then a circular cap of radius r0: pearls at the crests, necks at the troughs."""
    ze = zs + (k - 0.5) * lam

    def r_target(z):
        r = np.full_like(z, r0)
        mid = (z >= zs) & (z <= ze)
        r[mid] = r0 + amp * np.sin(2 * np.pi * (z[mid] - zs) / lam)
        cap = z > ze
        x = np.clip((z[cap] - ze) / r0, 0.0, 1.0)
        r[cap] = np.where(x < 1.0, r0 * np.sqrt(1.0 - x * x), -0.1)
        return r

    pearls = [zs + (j + 0.25) * lam for j in range(k)][::-1]
    necks = [zs + (j + 0.75) * lam for j in range(k - 1)][::-1]
    return r_target, pearls, necks, ze + r0


def bumps(amps, centres, r0=1.0, width=2.0, tip=Z_TIP):
    """Tube r0 with smooth cos^2 bumps of heights amps at centres, capped at tip."""
    def r_target(z):
        r = np.full_like(z, r0)
        for a, c in zip(amps, centres):
            x = (z - c) / width
            r += np.where(np.abs(x) < 0.5, a * np.cos(np.pi * x) ** 2, 0.0)
        cap = z > tip - r0
        x = (z[cap] - (tip - r0)) / r0
        r[cap] = np.where(x < 1.0, r0 * np.sqrt(np.clip(1.0 - x * x, 0, 1)), -0.1)
        return r
    return r_target


def analyse(pts, phi, cells, **kw):
    prof = an.membrane_profile(pts, phi, cells=cells)
    return prof, an.find_pearls(prof, **kw)


# ----------------------------------------------------------------- profile extraction
@pytest.mark.parametrize("kind", MESHES)
def test_linear_field_contour_is_exact(kind):
    """P1 interpolation of a linear field is exact, so the contour and r(z) must be too."""
    pts, cells = grid_mesh(**MESHES[kind])
    phi = pts[:, 1] - (0.5 + 0.1 * pts[:, 0])
    prof = an.membrane_profile(pts, phi, cells=cells)
    np.testing.assert_allclose(prof.r, 0.5 + 0.1 * prof.z, atol=1e-10)
    seg = prof.segments.reshape(-1, 2)
    np.testing.assert_allclose(seg[:, 1], 0.5 + 0.1 * seg[:, 0], atol=1e-10)
    assert prof.z[0] == 0.0 and prof.z[-1] == pytest.approx(L)
    assert np.median(np.diff(prof.z)) == pytest.approx(H, rel=0.25)


@pytest.mark.parametrize("kind", MESHES)
def test_tube_profile_radius_and_tip(kind):
    pts, cells = grid_mesh(**MESHES[kind])
    prof = an.membrane_profile(pts, tube_phi(pts), cells=cells)
    body = prof.z < Z_TIP - 1.0
    np.testing.assert_allclose(prof.r[body], 1.0, atol=0.01)
    cap = (prof.z >= Z_TIP - 1.0) & (prof.z <= Z_TIP)
    exact = np.sqrt(np.clip(1.0 - (prof.z[cap] - (Z_TIP - 1.0)) ** 2, 0, None))
    np.testing.assert_allclose(prof.r[cap], exact, atol=0.1)    # steep near the very tip
    assert np.all(prof.r[prof.z > Z_TIP + H] == 0.0)             # beyond the tip: outside
    assert prof.z_tip == pytest.approx(Z_TIP, abs=H)
    # the contour lies on the membrane
    seg = prof.segments.reshape(-1, 2)
    assert np.abs(capsule(seg, Z_TIP - 1.0, 1.0)).max() < 0.01
    mirror = prof.mirrored_segments()
    assert mirror.shape == (2 * len(prof.segments), 2, 2) and mirror[:, :, 1].min() < -0.9


def test_without_cells_grid_and_scattered():
    """Tensor grid without cells is used as is; scattered points are resampled."""
    pts, cells = grid_mesh()
    with_cells = an.membrane_profile(pts, tube_phi(pts), cells=cells)
    perm = np.random.default_rng(1).permutation(len(pts))         # order must not matter
    no_cells = an.membrane_profile(pts[perm], tube_phi(pts)[perm])
    np.testing.assert_allclose(no_cells.z, with_cells.z)
    np.testing.assert_allclose(no_cells.r, with_cells.r, atol=1e-9)

    jp, _ = grid_mesh(jitter=0.3)
    scattered = an.membrane_profile(np.column_stack([jp, np.zeros(len(jp))]), tube_phi(jp))
    body = scattered.z < Z_TIP - 1.0
    np.testing.assert_allclose(scattered.r[body], 1.0, atol=H)
    assert an.find_pearls(scattered).n_pearls == 0


def test_z_bins_count_and_positions():
    pts, cells = grid_mesh(jitter=0.3)
    phi = tube_phi(pts)
    prof = an.membrane_profile(pts, phi, z_bins=50, cells=cells)
    assert len(prof.z) == 50 and prof.z[0] == 0.0 and prof.z[-1] == pytest.approx(L)
    zq = np.array([11.5, 2.0, 13.0])
    prof = an.membrane_profile(pts, phi, z_bins=zq, cells=cells)
    np.testing.assert_allclose(prof.z, np.sort(zq))
    np.testing.assert_allclose(prof.r, [1.0, math.sqrt(1 - 0.5 ** 2), 0.0], atol=0.01)


def test_outermost_crossing_ignores_inner_bubble():
    """A phi > 0 bubble (a torus in 3D) inside the tube: r(z) stays the outer radius."""
    pts, cells = grid_mesh(jitter=0.3)
    bubble = np.hypot(pts[:, 0] - 6.0, pts[:, 1] - 0.5) - 0.25      # disc at (z, r) = (6, 0.5)
    d = np.maximum(capsule(pts, Z_TIP - 1.0, 1.0), -bubble)
    prof, pa = analyse(pts, field(d), cells)
    ring = np.abs(prof.segments[:, :, 0] - 6.0).max(axis=1) < 0.3
    assert np.any(ring & (prof.segments[:, :, 1].max(axis=1) < 0.8))   # the bubble is there
    np.testing.assert_allclose(prof.r[prof.z < Z_TIP - 1.0], 1.0, atol=0.01)
    assert pa.n_pearls == 0 and pa.connected


def test_filled_columns_reservoir():
    """Columns entirely inside (a reservoir filling the domain) get the domain radius."""
    pts, cells = grid_mesh(jitter=0.3)
    d = np.minimum(capsule(pts, Z_TIP - 1.0, 1.0), pts[:, 0] - 1.0)  # inside for z < 1
    prof, pa = analyse(pts, field(d), cells)
    assert np.all(prof.r[prof.z < 0.9] == RD)
    np.testing.assert_allclose(prof.r[(prof.z > 1.2) & (prof.z < 10.0)], 1.0, atol=0.01)
    assert pa.n_pearls == 0 and pa.connected


# ----------------------------------------------------------------- pearls
@pytest.mark.parametrize("kind", MESHES)
def test_straight_tube_has_no_pearls(kind):
    pts, cells = grid_mesh(**MESHES[kind])
    _, pa = analyse(pts, tube_phi(pts), cells)
    assert pa.n_pearls == 0 and pa.pearls == [] and pa.necks == []
    assert pa.connected and pa.gaps == []
    assert pa.min_neck_radius is None and pa.first_pearl_neck_ratio is None
    assert pa.tube_radius == pytest.approx(1.0, abs=0.01)
    assert pa.threshold == pytest.approx(0.05, abs=0.001)


def test_noisy_tube_has_no_pearls_but_noise_is_seen_without_threshold():
    pts, cells = grid_mesh(jitter=0.3)
    phi = tube_phi(pts) + np.random.default_rng(2).uniform(-0.03, 0.03, len(pts))
    prof, pa = analyse(pts, phi, cells)
    assert pa.n_pearls == 0 and pa.connected
    # the same profile with a zero threshold is full of spurious "pearls": the threshold works
    assert an.find_pearls(prof, min_prominence=0.0).n_pearls > 5


@pytest.mark.parametrize("kind", MESHES)
def test_sphere_chain(kind):
    pts, cells = grid_mesh(**MESHES[kind])
    _, pa = analyse(pts, chain_phi(pts), cells)
    assert pa.n_pearls == 3 and pa.connected
    zp, rp = np.array(pa.pearls).T
    np.testing.assert_allclose(zp, CHAIN_C, atol=H)                 # tip first
    np.testing.assert_allclose(rp, CHAIN_R, atol=0.01)
    necks = chain_necks()
    assert len(pa.necks) == 2          # the tube behind joins the last sphere without a dip
    for (z, r), (zn, rn, slope) in zip(pa.necks, necks):
        assert z == pytest.approx(zn, abs=H)
        assert r == pytest.approx(rn, abs=slope * H)                # cusp: r error ~ slope*dz
    assert pa.min_neck_radius == pytest.approx(min(n[1] for n in necks), abs=0.1)
    assert pa.first_pearl_neck_ratio == pytest.approx(1.5 / necks[0][1], rel=0.06)
    assert pa.largest_pearl_radius == pytest.approx(1.5, abs=0.01)
    assert pa.smallest_pearl_radius == pytest.approx(1.3, abs=0.01)
    assert pa.z_tip == pytest.approx(Z_TIP, abs=H)


def test_sphere_chain_scattered_without_cells():
    pts, _ = grid_mesh(jitter=0.3)
    prof = an.membrane_profile(pts, chain_phi(pts))
    pa = an.find_pearls(prof)
    assert pa.n_pearls == 3
    np.testing.assert_allclose([p[0] for p in pa.pearls], CHAIN_C, atol=2 * H)
    np.testing.assert_allclose([p[1] for p in pa.pearls], CHAIN_R, atol=H)


@pytest.mark.parametrize("kind", MESHES)
def test_sine_chain_smooth_necks(kind):
    pts, cells = grid_mesh(**MESHES[kind])
    r_target, zp, zn, tip = sine_chain()
    _, pa = analyse(pts, profile_field(pts, r_target), cells)
    assert pa.n_pearls == 3 and len(pa.necks) == 2 and pa.connected
    np.testing.assert_allclose([p[0] for p in pa.pearls], zp, atol=H)
    np.testing.assert_allclose([p[1] for p in pa.pearls], 1.35, atol=0.01)
    np.testing.assert_allclose([n[0] for n in pa.necks], zn, atol=H)
    np.testing.assert_allclose([n[1] for n in pa.necks], 0.65, atol=0.01)
    assert pa.first_pearl_neck_ratio == pytest.approx(1.35 / 0.65, rel=0.02)
    assert pa.min_neck_radius == pytest.approx(0.65, abs=0.01)
    assert pa.z_tip == pytest.approx(tip, abs=H)


def test_neck_dip_behind_base_pearl_is_a_neck():
    """A dip below the tube between the base-most pearl and the tube counts as a neck."""
    pts, cells = grid_mesh(jitter=0.3)
    r_target = bumps([0.4, -0.3], [Z_TIP - 2.5, Z_TIP - 4.0], width=1.5)
    _, pa = analyse(pts, profile_field(pts, r_target), cells)
    assert pa.n_pearls == 1 and len(pa.necks) == 1
    assert pa.pearls[0][0] == pytest.approx(Z_TIP - 2.5, abs=H)
    assert pa.necks[0] == pytest.approx((Z_TIP - 4.0, 0.7), abs=H)
    assert pa.first_pearl_neck_ratio == pytest.approx(1.4 / 0.7, rel=0.03)


def test_tip_bulge_is_a_pearl_only_above_threshold():
    pts, cells = grid_mesh(jitter=0.3)

    def bulb(R):   # tube r0 = 1 ending in a sphere of radius R
        c = Z_TIP - R
        return field(np.minimum(capsule(pts, c, 1.0), sphere(pts, c, R)))

    _, pa = analyse(pts, bulb(1.3), cells)
    assert pa.n_pearls == 1 and pa.necks == [] and pa.min_neck_radius is None
    assert pa.pearls[0] == pytest.approx((Z_TIP - 1.3, 1.3), abs=H)
    assert pa.first_pearl_neck_ratio == pytest.approx(1.3, abs=0.02)    # joins the tube
    _, pa = analyse(pts, bulb(1.03), cells)                             # 3 % < 5 % threshold
    assert pa.n_pearls == 0
    _, pa = analyse(pts, bulb(1.03), cells, min_prominence=0.015, relative=False)
    assert pa.n_pearls == 1 and pa.threshold == 0.015


def test_neck_behind_tip_makes_tip_segment_a_pearl():
    """The tip segment cut off by a neck is the first pearl, even before it swells."""
    pts, cells = grid_mesh(jitter=0.3)
    r_target = bumps([-0.2], [Z_TIP - 3.0], width=1.5)
    _, pa = analyse(pts, profile_field(pts, r_target), cells)
    assert pa.n_pearls == 1 and len(pa.necks) == 1
    assert pa.necks[0] == pytest.approx((Z_TIP - 3.0, 0.8), abs=H)
    assert Z_TIP - 3.0 < pa.pearls[0][0] < Z_TIP - 1.0


# ----------------------------------------------------------------- pinch-off
@pytest.mark.parametrize("kind", MESHES)
def test_pinched_chain_is_disconnected(kind):
    pts, cells = grid_mesh(**MESHES[kind])
    r_target, zp, zn, _ = sine_chain(r0=0.7, amp=0.9)     # necks at r0 - amp < 0: pinched
    _, pa = analyse(pts, profile_field(pts, r_target), cells)
    assert not pa.connected and len(pa.gaps) == 2
    assert pa.n_pearls == 3
    np.testing.assert_allclose([p[0] for p in pa.pearls], zp, atol=H)
    np.testing.assert_allclose([n[0] for n in pa.necks], zn, atol=H)   # gap centres
    assert pa.min_neck_radius == 0.0
    assert pa.first_pearl_neck_ratio == math.inf
    for (a, b), z in zip(pa.gaps, zn):                                  # both from the tip
        assert a < z < b
    d = an.to_dict(pa)
    json.dumps(d, allow_nan=False)
    assert d["first_pearl_neck_ratio"] is None and d["connected"] is False


def test_detached_tip_sphere():
    pts, cells = grid_mesh(jitter=0.3)
    d = np.minimum(capsule(pts, 8.0, 1.0), sphere(pts, Z_TIP - 1.2, 1.2))  # gap 9 < z < 9.6
    _, pa = analyse(pts, field(d), cells)
    assert not pa.connected and pa.n_pearls == 1
    assert pa.pearls[0] == pytest.approx((Z_TIP - 1.2, 1.2), abs=H)
    assert pa.gaps[0][0] == pytest.approx(9.0, abs=H) and pa.gaps[0][1] == pytest.approx(9.6, abs=H)
    assert pa.necks[0][1] == 0.0 and pa.necks[0][0] == pytest.approx(9.3, abs=H)


def test_empty_field():
    pts, cells = grid_mesh(h=0.1)
    prof, pa = analyse(pts, np.ones(len(pts)), cells)
    assert np.all(prof.r == 0) and len(prof.segments) == 0
    assert pa.n_pearls == 0 and not pa.connected and pa.z_tip is None


# ----------------------------------------------------------------- order of appearance
def bump_history(schedule, centres, drift=0.05):
    pts, cells = grid_mesh(jitter=0.3)
    history = []
    for t, amps in enumerate(schedule):
        cs = [c - drift * t for c in centres]             # pearls move a little each step
        phi = profile_field(pts, bumps(amps, cs))
        history.append(analyse(pts, phi, cells, t=0.5 * t)[1])
    return history


CENTRES = [Z_TIP - 2.0, Z_TIP - 4.0, Z_TIP - 6.0]


def test_pearl_order_tip_first():
    schedule = [[0, 0, 0], [0.3, 0, 0], [0.35, 0.3, 0], [0.4, 0.35, 0], [0.4, 0.35, 0.3]]
    history = bump_history(schedule, CENTRES)
    assert [pa.n_pearls for pa in history] == [0, 1, 2, 2, 3]
    order = an.pearl_order(history)
    assert order.tip_first
    t, z, dist = map(np.array, zip(*order.appeared))
    np.testing.assert_allclose(t, [0.5, 1.0, 2.0])
    np.testing.assert_allclose(z, [CENTRES[0] - 0.05, CENTRES[1] - 0.1, CENTRES[2] - 0.2], atol=H)
    assert np.all(np.diff(dist) > 0)
    # round trip through JSON gives the same answer
    back = [an.pearl_analysis_from_dict(json.loads(json.dumps(an.to_dict(pa)))) for pa in history]
    assert an.pearl_order(back) == order


def test_pearl_order_not_tip_first():
    schedule = [[0, 0, 0.3], [0, 0.3, 0.35], [0.3, 0.35, 0.4]]    # base pearl first
    order = an.pearl_order(bump_history(schedule, CENTRES))
    assert len(order.appeared) == 3 and not order.tip_first
    np.testing.assert_allclose([a[1] for a in order.appeared],
                               [CENTRES[2], CENTRES[1] - 0.05, CENTRES[0] - 0.1], atol=H)


def test_pearl_order_matching_and_retracting_tip():
    """Moving pearls are tracked, not re-counted; distance is to the tip of the time."""
    pa = lambda t, ztip, zs: an.PearlAnalysis(pearls=[(z, 1.2) for z in zs], n_pearls=len(zs),
                                              z_tip=ztip, tube_radius=1.0, t=t)
    hist = [pa(0, 10.0, []), pa(1, 10.0, [9.0]), pa(2, 9.5, [8.6, 6.0]), pa(3, 9.0, [8.2, 5.7])]
    order = an.pearl_order(hist)
    assert order.appeared == [(1.0, 9.0, 1.0), (2.0, 6.0, 3.5)] and order.tip_first
    # with a tolerance below the pearl drift every snapshot looks new
    assert len(an.pearl_order(hist, match_tol=0.1).appeared) == 5
    # explicit times override, empty history is not tip first
    assert an.pearl_order(hist, times=[0, 10, 20, 30]).appeared[0][0] == 10.0
    assert an.pearl_order([]) == an.PearlOrder([], False)
    # a new pearl nearer the tip than an older one breaks tip-first order
    hist.append(pa(4, 9.0, [8.2, 5.7, 7.0]))
    assert not an.pearl_order(hist).tip_first


# ----------------------------------------------------------------- serialisation, speed
def test_to_dict_is_json():
    pts, cells = grid_mesh(jitter=0.3)
    prof, pa = analyse(pts, chain_phi(pts), cells, t=1.5)
    d = an.to_dict(pa)
    s = json.dumps(d, allow_nan=False)
    assert json.loads(s)["n_pearls"] == 3 and d["t"] == 1.5
    assert an.pearl_analysis_from_dict(json.loads(s)) == pa
    p = json.loads(json.dumps(prof.to_dict(), allow_nan=False))
    assert len(p["z"]) == len(prof.z) and np.array(p["segments"]).shape == prof.segments.shape
    assert p["z_tip"] == pytest.approx(prof.z_tip)
    assert "segments" not in an.to_dict(prof, include_segments=False)
    json.dumps(an.pearl_order([pa]).to_dict(), allow_nan=False)


def test_speed_1e5_vertices():
    """The analysis runs every step: well under 0.1 s for 1e5 vertices."""
    pts, cells = grid_mesh(jitter=0.3, h=0.018, length=L, radius=RD)
    assert len(pts) > 1e5
    phi = chain_phi(pts)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        pa = an.find_pearls(an.membrane_profile(pts, phi, cells=cells))
        best = min(best, time.perf_counter() - t0)
    assert pa.n_pearls == 3
    assert best < 0.1
