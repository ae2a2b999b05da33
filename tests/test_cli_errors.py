"""Bad input: one line naming the problem, exit 2, no traceback, nothing written."""
import pytest

from conftest import ROOT, cli


@pytest.mark.parametrize("args, fragment", [
    (["run", "no-such-scene"], "unknown scene 'no-such-scene'"),
    (["run", "tip-pearling", "--set", "model.nope=1"], "unknown key 'model.nope'"),
    (["run", "tip-pearling", "--set", "model.eps=abc"], "model.eps must be a number"),
    (["run", "tip-pearling", "--set", "model.eps=0"], "model.eps must be > 0"),
    (["run", "tip-pearling", "--set", "mesh.h=-1"], "mesh.h must be > 0"),
    (["run", "tip-pearling", "--set", "geometry.radius=50"], "does not fit"),
    (["run", "tip-pearling", "--set", "time.t_end=-5"], "time.t_end must be >= 0"),
    (["run", "tip-pearling", "--bogus"], "unrecognized arguments"),
    (["show", "tip-pearling", "--set", "model.area_constraint=maybe"], "must be one of"),
])
def test_bad_input(tmp_path, args, fragment):
    out = tmp_path / "out"
    if args[0] == "run":
        args = args + ["--out", str(out)]
    p = cli(*args, check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists()


def test_unreadable_toml_names_the_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[model]\neps = 1.0\nc0 = = 0.1\n")
    p = cli("run", f, "--out", tmp_path / "out", check=False)
    assert p.returncode == 2 and "line 3" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_output_folder_that_cannot_be_written(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = cli("run", "tip-pearling", "--out", blocker / "sub", "--set", "time.t_end=0", check=False)
    assert p.returncode == 2 and "output folder" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_list_and_show():
    p = cli("list")
    assert "tip-pearling" in p.stdout
    p = cli("show", "tip-pearling", "--set", "model.eps=0.5")
    assert "eps = 0.5" in p.stdout and "[model]" in p.stdout


def test_list_sorts_by_scene_name():
    """Every shipped scene once, in the order of its name (not of its file name, where
    'tip-pearling-3d.toml' sorts before 'tip-pearling.toml')."""
    names = [line.split()[0] for line in cli("list").stdout.splitlines()]
    assert names == sorted(f.stem for f in (ROOT / "dolfinx_pearl" / "scenes").glob("*.toml"))
    assert names.index("tip-pearling") < names.index("tip-pearling-3d")
