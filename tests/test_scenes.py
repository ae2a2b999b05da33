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


# -- the typed scene: generated from the schema, frozen, and exactly today's plain data ------
def test_scene_sections_are_the_schema():
    """Every schema key is an attribute of its section, in schema order, defaulting to the
    schema's default (lists as tuples); nothing else is."""
    import dataclasses
    for kind, schema in (("pde", scenes.PDE_SCHEMA), ("energetics", scenes.ENERGETICS_SCHEMA)):
        p = scenes.resolve({"scene": {"kind": kind}})
        for section, keys in schema.items():
            fields = dataclasses.fields(getattr(p, section))
            assert [f.name for f in fields] == list(keys)
            for f in fields:
                assert f.metadata["doc"] == keys[f.name].doc
                default = keys[f.name].default
                if (section, f.name) in (("geometry", "fine_radius"), ("geometry", "fine_margin"),
                                         ("scene", "kind")):
                    continue  # resolved from the radius; given
                assert scenes._plain(getattr(getattr(p, section), f.name)) == default


def test_scene_is_frozen():
    """A resolved scene cannot be changed in place: a changed copy is dataclasses.replace."""
    import dataclasses
    p = scenes.load("tip-pearling", ['solver.petsc={ksp_type="gmres"}', "time.output_times=[1, 2]"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.model.eps = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.model = p.time
    with pytest.raises(TypeError):
        p.solver.petsc["ksp_type"] = "cg"
    with pytest.raises(AttributeError):
        p.time.output_times.append(3.0)
    assert p.solver.petsc["ksp_type"] == "gmres" and p.time.output_times == (1.0, 2.0)
    shorter = dataclasses.replace(p.time, t_end=5.0)
    assert shorter.t_end == 5.0 and p.time.t_end != 5.0 and shorter.dt == p.time.dt


def test_scene_pickles():
    """mpi4py sends a scene between ranks by pickling it."""
    import pickle
    p = scenes.load("tip-pearling", ['solver.petsc={ksp_type="gmres"}'])
    assert pickle.loads(pickle.dumps(p)) == p


@pytest.mark.parametrize("name", sorted(scenes.available()))
def test_show_prints_the_scene_dict(name):
    """`show SCENE` prints to_toml(scene), exit 0, and that TOML reads back as scene.to_dict()
    (derived values and the source included): the TOML and the summary's parameters agree."""
    import tomllib
    from conftest import cli
    shown = cli("show", name).stdout
    p = scenes.load(name)
    assert shown == scenes.to_toml(p) == p.to_toml()
    assert tomllib.loads(shown) == p.to_dict()


def test_run_records_the_scene_dict(tiny_tube_run):
    """A finished run's summary.json `parameters` is scene.to_dict() and its scene.toml is
    to_toml(scene) of the scene it ran."""
    import json
    p = scenes.load(tiny_tube_run.parent / "tiny-tube.toml")
    assert json.loads((tiny_tube_run / "summary.json").read_text())["parameters"] == p.to_dict()
    assert (tiny_tube_run / "scene.toml").read_text() == p.to_toml()
