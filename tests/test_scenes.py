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


def test_tip_pearling_3d_is_the_main_jobs_physics_in_3d():
    """tip-pearling-3d: tip-pearling's tube radius, C0 lambda, eps, reservoir, domain radius,
    perturbation and time keys, in the 3D quarter at h = eps on the AMG-only solver, XDMF not
    every step; a shorter tube of ~1e5 unknowns where the shipped 190-long one would have ~4e5
    (the door's estimate, results/3d/README.md "tip-pearling-3d")."""
    p3, p = scenes.load("tip-pearling-3d"), scenes.load("tip-pearling")
    assert (p3.geometry.coordinates, p3.geometry.symmetry, p3.solver.linear) == ("3d", "quarter", "gmres-amg")
    assert p3.mesh.h == p3.model.eps
    same = {"geometry": ("shape", "radius", "cap", "domain_radius", "fine_radius", "fine_margin"),
            "mesh": ("h_far",), "model": ("eps", "c0", "area_constraint", "mobility", "kT"),
            "boundary": ("base",), "initial": ("perturbation", "modes", "seed", "relax"),
            "time": ("t_end", "dt", "dt_max", "scheme", "adaptive")}
    for section, keys in same.items():
        for key in keys:
            assert getattr(getattr(p3, section), key) == getattr(getattr(p, section), key), (section, key)
    assert p3.derived.c0 == p.derived.c0 and p3.derived.c0_lambda == 0.68
    assert p3.geometry.domain_length - p3.geometry.length == p.geometry.domain_length - p.geometry.length
    assert p3.output.every > 1 and p3.output.pearls
    unknowns = scenes.estimate_unknowns(p3, scenes.estimate_nodes(p3))
    full = scenes.load("tip-pearling-3d", [f"geometry.length={p.geometry.length}",
                                           f"geometry.domain_length={p.geometry.domain_length}"])
    assert 1e5 < unknowns < 2e5 < 4e5 < scenes.estimate_unknowns(full, scenes.estimate_nodes(full))
