"""Debian 12 (dolfinx 0.5) and Debian 13 (dolfinx 0.9) side by side on this machine.

For each release, through `./run.sh on-debian R ...` (the host's own release runs directly):
  * the main job, `mpirun -n 2 python -m dolfinx_pearl` (default scene): wall time, steps,
    Newton iterations, final energy, pearls;
  * `same-mesh`: a short tube on the structured mesh with a fixed dt (serial), whose mesh does not
    depend on gmsh's unstructured mesher, so its history can be compared to round-off;
  * the oracle and cross-check tests (sharp-interface energies, explicit FD vs FEM,
    serial vs MPI, restart exactness), with their outcome and time.
Then compares the releases column by column and writes platforms.csv, platforms.json and
table.md here.  Runs go to results/platforms/runs/ (not committed).  About 20 min.

    ./run.sh exec python results/platforms/platforms.py [--skip-main]
"""
import argparse
import csv
import json
import os
import pathlib
import re
import subprocess
import time

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
RUNS = HERE / "runs"
RELEASES = (12, 13)
SAME_MESH = ["--set", "mesh.structured=true", "--set", "mesh.h=1", "--set", "geometry.radius=6",
             "--set", "geometry.length=60", "--set", "geometry.domain_length=70",
             "--set", "geometry.domain_radius=14", "--set", "geometry.fine_radius=10",
             "--set", "time.adaptive=fixed", "--set", "time.dt=20", "--set", "time.t_end=2000",
             "--set", "output.pearls=true", "--set", "output.progress=false"]
TESTS = ["tests/test_oracles.py", "tests/test_fd_explicit.py", "tests/test_parallel.py",
         "tests/test_restart.py", "tests/test_energetics.py"]
COMPARED = ("t", "dt", "newton_its", "energy_helfrich", "area", "volume", "n_pearls", "min_neck")


def on_debian(release, *args, log):
    t0 = time.perf_counter()
    with open(log, "w") as f:
        p = subprocess.run([str(ROOT / "run.sh"), "on-debian", str(release), *args],
                           stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
    return p.returncode, time.perf_counter() - t0


def history(run_dir):
    with open(run_dir / "history.csv") as f:
        return list(csv.DictReader(f))


def run_release(release, skip_main):
    out = {"release": release}
    RUNS.mkdir(parents=True, exist_ok=True)
    jobs = [("same_mesh", ["py", "run", "tip-pearling", *SAME_MESH])]
    if not skip_main:
        jobs.insert(0, ("main", ["mpi", "2", "run", "tip-pearling", "--set", "output.progress=false"]))
    for job, args in jobs:
        run_dir = RUNS / f"{job}-debian{release}"
        load_before = os.getloadavg()[0]  # a shared machine: say how busy it was
        rc, wall = on_debian(release, *args, "--out", str(run_dir), "--overwrite",
                             log=RUNS / f"{job}-debian{release}.log")
        s = json.loads((run_dir / "summary.json").read_text())
        out[job] = {"exit": rc, "process_s": wall, "run_s": s["wall_s"], "status": s["status"],
                    "steps": s["steps"], "t": s["t"], "newton_its": s["newton_its_total"],
                    "rejected": s["rejected_steps"], "unknowns": s["unknowns_total"],
                    "energy_initial": s["energy_helfrich_initial"], "energy_final": s["energy_helfrich"],
                    "n_pearls": len(s.get("pearls") or []), "min_neck": s.get("min_neck_radius"),
                    "versions": s["versions"], "load_before": load_before,
                    "load_after": os.getloadavg()[0]}
    log = RUNS / f"tests-debian{release}.log"
    rc, wall = on_debian(release, "exec", "python", "-m", "pytest", "-q", "-p", "no:cacheprovider",
                         "-m", "not mpi", *TESTS, log=log)
    tail = [ln for ln in log.read_text().splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    out["tests"] = {"exit": rc, "s": wall, "result": tail[-1].strip("= ") if tail else "no result line"}
    return out


def max_rel_diff(a, b, column):
    """Largest |a - b| / max(|a|, |b|, tiny) over the common steps of two histories."""
    worst = 0.0
    for ra, rb in zip(a, b):
        if ra.get(column, "") in ("", None) or rb.get(column, "") in ("", None):
            continue
        x, y = float(ra[column]), float(rb[column])
        worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-300))
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-main", action="store_true", help="only the same-mesh run and the tests")
    a = ap.parse_args()
    results = [run_release(r, a.skip_main) for r in RELEASES]
    jobs = ["main", "same_mesh"] if not a.skip_main else ["same_mesh"]
    agreement = {}
    for job in jobs:
        h = [history(RUNS / f"{job}-debian{r}") for r in RELEASES]
        agreement[job] = {"steps": [len(x) - 1 for x in h],
                          **{c: max_rel_diff(h[0], h[1], c) for c in COMPARED}}
    (HERE / "platforms.json").write_text(json.dumps({"releases": results, "agreement": agreement},
                                                    indent=2) + "\n")
    rows = []
    for r in results:
        for job in jobs:
            j = r[job]
            rows.append({"release": r["release"], "job": job, "dolfinx": j["versions"]["dolfinx"],
                         "petsc": j["versions"]["petsc"], "gmsh": j["versions"]["gmsh"],
                         "python": j["versions"]["python"], "status": j["status"],
                         "process_s": round(j["process_s"], 1), "run_s": round(j["run_s"], 1),
                         "steps": j["steps"], "newton_its": j["newton_its"], "rejected": j["rejected"],
                         "unknowns": j["unknowns"], "energy_final": j["energy_final"],
                         "n_pearls": j["n_pearls"], "min_neck": j["min_neck"],
                         "load_1min": f"{j['load_before']:.1f}-{j['load_after']:.1f}"})
    with open(HERE / "platforms.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    md += ["| " + " | ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row.values()) + " |"
           for row in rows]
    md += ["", "| tests (serial, " + ", ".join(TESTS) + ") | exit | s | result |", "|---|---|---|---|"]
    md += [f"| Debian {r['release']} | {r['tests']['exit']} | {r['tests']['s']:.0f} | {r['tests']['result']} |"
           for r in results]
    md += ["", "| job | steps (12, 13) | " + " | ".join(f"max rel diff {c}" for c in COMPARED) + " |",
           "|" + "---|" * (2 + len(COMPARED))]
    md += [f"| {job} | {ag['steps']} | " + " | ".join(f"{ag[c]:.2e}" for c in COMPARED) + " |"
           for job, ag in agreement.items()]
    (HERE / "table.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
