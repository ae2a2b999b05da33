"""./run.sh on-debian: refusals at the door, and the one allowed skip (no disk room for a root)."""
import os
import pathlib
import subprocess

import pytest

from conftest import ROOT

HOST = next(line.split("=")[1].strip().strip('"') for line in pathlib.Path("/etc/os-release").read_text().splitlines()
            if line.startswith("VERSION_ID="))
OTHER = "12" if HOST.startswith("13") else "13"


def run_sh(*args, env=None):
    return subprocess.run([str(ROOT / "run.sh"), *args], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, **(env or {})))


def test_unknown_release_is_refused():
    p = run_sh("on-debian", "11", "py", "list")
    assert p.returncode == 2 and "on-debian takes 12 or 13, not '11'" in p.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_no_room_for_a_root_is_exit_75_and_one_loud_line(tmp_path):
    small = tmp_path / "roots"
    small.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(small)]).returncode != 0:
        pytest.skip("tmpfs mount not permitted here")
    try:
        p = run_sh("on-debian", OTHER, "py", "list", env={"PEARL_ROOTS": str(small)})
        assert p.returncode == 75, p.stderr
        assert f"NO ROOM for a Debian {OTHER} root" in p.stderr
        assert not any(small.glob("debian-*")), "nothing half-built is left"
    finally:
        subprocess.run(["umount", str(small)])
