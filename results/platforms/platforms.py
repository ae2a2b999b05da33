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

from dolfinx_pearl import study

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


def run_release(release, skip_main):
    """Run the jobs and the tests of one release; each leaves a small record beside its folder."""
    RUNS.mkdir(parents=True, exist_ok=True)
    jobs = [("same_mesh", ["py", "run", "tip-pearling", *SAME_MESH])]
    if not skip_main:
        jobs.insert(0, ("main", ["mpi", "2", "run", "tip-pearling", "--set", "output.progress=false"]))
    for job, args in jobs:
        load_before = os.getloadavg()[0]  # a shared machine: say how busy it was
        rc, wall = on_debian(release, *args, "--out", str(RUNS / f"{job}-debian{release}"), "--overwrite",
                             log=RUNS / f"{job}-debian{release}.log")
        (RUNS / f"{job}-debian{release}.json").write_text(json.dumps(
            {"exit": rc, "process_s": wall, "load_before": load_before, "load_after": os.getloadavg()[0]}))
    log = RUNS / f"tests-debian{release}.log"
    rc, wall = on_debian(release, "exec", "python", "-m", "pytest", "-q", "-p", "no:cacheprovider",
                         "-m", "not mpi", *TESTS, log=log)
    (RUNS / f"tests-debian{release}.json").write_text(json.dumps({"exit": rc, "s": wall}))


def collect(release, job):
    """What the run folder says (an unfinished run: its status and the steps it has)."""
    run_dir = RUNS / f"{job}-debian{release}"
    if not (run_dir / "summary.json").is_file():
        return None
    s = json.loads((run_dir / "summary.json").read_text())
    record = RUNS / f"{job}-debian{release}.json"
    rec = json.loads(record.read_text()) if record.is_file() else {}
    rows = study.read_history(run_dir)
    last = rows[-1] if rows else {}
    return {"status": s["status"], "process_s": rec.get("process_s"), "run_s": s.get("wall_s"),
            "steps": int(last.get("step", 0)), "t": float(last.get("t", 0.0)),
            "newton_its": sum(int(r["newton_its"]) for r in rows),
            "rejected": int(last.get("rejected_steps", 0) or 0), "unknowns": s.get("unknowns_total"),
            "energy_final": float(last["energy_helfrich"]) if last else None,
            "n_pearls": last.get("n_pearls"), "min_neck": last.get("min_neck"),
            "versions": s["versions"],
            "load_1min": (f"{rec['load_before']:.1f}-{rec['load_after']:.1f}" if rec else "")}


def collect_tests(release):
    log, record = RUNS / f"tests-debian{release}.log", RUNS / f"tests-debian{release}.json"
    if not log.is_file():
        return None
    tail = [ln for ln in log.read_text().splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    rec = json.loads(record.read_text()) if record.is_file() else {}
    return {"exit": rec.get("exit", ""), "s": rec.get("s"),
            "result": tail[-1].strip("= ") if tail else "no result line"}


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
    ap.add_argument("--collect", action="store_true", help="no runs: tables from the run folders there are")
    a = ap.parse_args()
    if not a.collect:
        for r in RELEASES:
            run_release(r, a.skip_main)
    rows, agreement = [], {}
    for job in ("main", "same_mesh"):
        got = {r: collect(r, job) for r in RELEASES}
        for r, j in got.items():
            if j:
                v = j.pop("versions")
                rows.append({"release": r, "job": job, "dolfinx": v["dolfinx"], "petsc": v["petsc"],
                             "gmsh": v["gmsh"], "python": v["python"], **j})
        if all(got.values()):
            h = [study.read_history(RUNS / f"{job}-debian{r}") for r in RELEASES]
            agreement[job] = {"steps": [len(x) - 1 for x in h],
                              "common_steps": min(len(x) for x in h) - 1,
                              **{c: max_rel_diff(h[0], h[1], c) for c in COMPARED}}
    tests = {r: collect_tests(r) for r in RELEASES}
    (HERE / "platforms.json").write_text(json.dumps({"runs": rows, "tests": tests, "agreement": agreement},
                                                    indent=2) + "\n")
    with open(HERE / "platforms.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    md += ["| " + " | ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row.values()) + " |"
           for row in rows]
    md += ["", "| tests (serial: " + ", ".join(TESTS) + ") | exit | s | result |", "|---|---|---|---|"]
    md += [f"| Debian {r} | {t['exit']} | {'' if t['s'] is None else round(t['s'])} | {t['result']} |"
           for r, t in tests.items() if t]
    md += ["", "| job | steps (12, 13) | common steps | "
           + " | ".join(f"max rel diff {c}" for c in COMPARED) + " |", "|" + "---|" * (3 + len(COMPARED))]
    md += [f"| {job} | {ag['steps']} | {ag['common_steps']} | " + " | ".join(f"{ag[c]:.2e}" for c in COMPARED) + " |"
           for job, ag in agreement.items()]
    (HERE / "table.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
