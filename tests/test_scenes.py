"""Scene parsing and validation (no dolfinx)."""
import math

import pytest

from dolfinx_pearl import scenes


def test_default_scene_resolves_paper_units():
    p = scenes.load("tip-pearling")
    assert p.geometry.shape == "tube"
    # C0 lambda = 0.68 with lambda = r/2 for a cylinder
    assert math.isclose(p.derived.c0, 0.68 / (p.geometry.radius / 2))
    assert p.boundary.base == "reservoir"


def test_set_overrides_and_roundtrip(tmp_path):
    p = scenes.load("tip-pearling", ["model.eps=0.5", "model.area_constraint=global",
                                     "time.output_times=[1.0, 2.0]", "model.c0=0.1"])
    assert p.model.eps == 0.5 and p.model.area_constraint == "global"
    assert p.time.output_times == (1.0, 2.0) and p.derived.c0 == 0.1
    f = tmp_path / "again.toml"
    f.write_text(scenes.to_toml(p))
    q = scenes.load(f)
    for section in ("geometry", "mesh", "model", "time", "solver", "output"):
        assert getattr(q, section) == getattr(p, section)


@pytest.mark.parametrize("override, fragment", [
    (["model.foo=1"], "unknown key 'model.foo'"),
    (["bogus.x=1"], "unknown section 'bogus'"),
    (["model.eps=0"], "model.eps must be > 0"),
    (["model.eps=-1"], "model.eps must be > 0"),
    (["mesh.h=0"], "mesh.h must be > 0"),
    (["model.eps='a'"], "model.eps must be a number"),
    (["time.t_end=-1"], "time.t_end must be >= 0"),
    (["geometry.radius=39"], "geometry.radius=39 does not fit"),
    (["model.area_constraint=sometimes"], "model.area_constraint must be one of"),
    (["model.degree=1.5"], "model.degree must be an integer"),
    (["output.fields=['phi', 'sigma']"], "'sigma' is a field only"),
    (["model.c0=true"], "model.c0 must be a number"),
    (["eps=1"], "section.key"),
])
def test_bad_input_is_named(override, fragment):
    with pytest.raises(scenes.SceneError) as e:
        scenes.load("tip-pearling", override)
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_scene_and_bad_toml(tmp_path):
    with pytest.raises(scenes.SceneError, match="unknown scene 'nope'"):
        scenes.load("nope")
    f = tmp_path / "bad.toml"
    f.write_text("[model]\neps = 1.0\nc0 = = 2\n")
    with pytest.raises(scenes.SceneError, match="line 3"):
        scenes.load(f)
