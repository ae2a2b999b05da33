"""Short, coarse versions of the paper's PDE scenes: the qualitative result, not the numbers.

A thin tube (r0 = 6 eps, h = eps) evolves in seconds what the shipped scenes (r0 = 15 eps,
h = eps/2) take minutes for; the full runs and their numbers are in results/paper/.
"""
import pytest

from conftest import cli, history, summary

SMALL_TUBE = ["--set", "geometry.radius=6", "--set", "geometry.length=60",
              "--set", "geometry.domain_length=70", "--set", "geometry.domain_radius=16",
              "--set", "mesh.h=1", "--set", "time.t_end=1e5"]


def _run(tmp_path, scene, *extra):
    out = tmp_path / scene
    cli("run", scene, "--out", out, *SMALL_TUBE, *extra)
    return summary(out), history(out)


def test_tip_pearling_pearls_form_one_by_one_from_the_tip(tmp_path):
    s, rows = _run(tmp_path, "tip-pearling")
    assert s["status"] == "completed"
    assert s["n_pearls"] >= 2
    assert s["pearls_tip_first"]                       # each new pearl further from the tip
    assert s["connected"] and s["min_neck_radius"] > 0  # no change of topology
    tip = max(z for _, z, _ in s["pearl_order"]["appeared"])
    assert s["pearl_order"]["appeared"][0][1] == tip   # the first one at the tip
    counts = [int(r["n_pearls"]) for r in rows]
    assert counts[0] == 0 and max(counts) >= 2


def test_onset_first_pearl_at_the_tip_with_a_neck(tmp_path):
    s, _ = _run(tmp_path, "onset")
    assert s["status"] == "completed" and s["connected"]
    z_first = s["pearls"][0][0]
    assert z_first > 0.6 * 60                          # the tip-most pearl is at the tip end
    assert s["first_pearl_neck_ratio"] > 1.5           # a real neck, not a ripple
    assert s["pearl_order"]["appeared"][0][1] == pytest.approx(max(a[1] for a in s["pearl_order"]["appeared"]))


def test_inhomogeneous_tip_pearl_grows_largest(tmp_path):
    """C0 lambda = 1.1 on a shorter r0 = 10 tube at h = eps (t = 5e4, before the tip neck
    closes at ~5.8e4 here): a chain whose tip pearl has outgrown the others."""
    out = tmp_path / "inhomogeneous"
    cli("run", "inhomogeneous", "--out", out, "--set", "geometry.length=100",
        "--set", "geometry.domain_length=110", "--set", "geometry.domain_radius=30",
        "--set", "mesh.h=1", "--set", "time.t_end=5e4")
    s = summary(out)
    assert s["status"] == "completed" and s["connected"]
    assert s["n_pearls"] >= 2
    radii = [r for _, r in s["pearls"]]                # tip first
    assert radii[0] == max(radii)
    assert s["pearl_size_ratio"] > 1.15
