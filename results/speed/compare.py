"""The main job side by side: named solver / stepping configurations run alternately.

    ./run.sh exec python results/speed/compare.py shipped telescope --rounds 2   # A B A B
    ./run.sh exec python results/speed/compare.py --report                        # tables only

Each run is the full default scene (`tip-pearling`, t_end = 3e6) under `mpirun -n 2`, one at a
time, into results/speed/runs/<config>-<round>/ (not committed).  Every finished run appends
one row to runs.csv (wall time, load average, steps, rejections, Newton iterations, Jacobian
builds = LU factorisations, the time split, final energy, pearls, necks); --report writes
compare.md / compare.csv: each run against the shipped run of its round -- the wall ratio, and
its counts of factorisations, solves and assemblies priced at that shipped run's cost per call
(a ratio the machine's load does not enter) -- and the step floor.  Acceptance: the same number
of pearls and the final energy within 1e-3 relative of the shipped run.  The run folders (and
so --report) need the summaries of runs/; runs.csv is what is committed of them.
"""
import argparse
import csv
import json
import os
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
CSV = HERE / "runs.csv"

# LU of the whole system gathered on one rank (PCTELESCOPE): bit-for-bit parallel runs
TELESCOPE = ["-pc_type", "telescope", "-pc_telescope_reduction_factor", "2",
             "-telescope_ksp_type", "preonly", "-telescope_pc_type", "lu",
             "-telescope_pc_factor_mat_solver_type", "mumps", "-telescope_mat_mumps_icntl_14", "200"]
METIS_TELESCOPE = ["-telescope_mat_mumps_icntl_7", "5"]

LEVELS = ['time.adaptive="error"', "time.dt_levels=2", 'solver.jacobian_reuse="dt"']

# name -> (scene --set items, further CLI options)
CONFIGS = {
    "shipped": ([], []),
    "telescope": ([], TELESCOPE),
    "telescope-metis": ([], TELESCOPE + METIS_TELESCOPE),
    # BE, dt on levels 2^k by the local error estimate, the factor kept while dt is unchanged
    "levels": (LEVELS, []),
    # round 1's levels: the code before a step accepted above the aim moved a level down (before 579982f)
    "levels-v1": (LEVELS, []),
    "levels-telescope": (LEVELS, TELESCOPE),
    # as levels at the error level of the shipped run's pearling phase (its estimate afterwards,
    # implied_error.py: median 1.2e-2, 90th percentile 4.9e-2)
    "levels-tol6e-2": (LEVELS + ["time.tol=6e-2"], []),
    # as levels, a reused factor kept until the residual falls by less than 2x per iteration
    "levels-c05": (LEVELS + ["solver.reuse_contraction=0.5"], []),
    "levels-c05-telescope": (LEVELS + ["solver.reuse_contraction=0.5"], TELESCOPE),
    # exact Newton (J every iteration, so the same steps as shipped) solved by GMRES with the LU
    # factor of an earlier J, renewed when GMRES needs more than 10 iterations
    "factor": (['solver.jacobian_reuse="factor"'], []),
    # the same with the inner solve to 1e-4 relative (inexact Newton)
    "factor-rtol4": (['solver.jacobian_reuse="factor"'], ["-ksp_rtol", "1e-4"]),
    # the block solver (FGMRES, the f'-Schur model with its dt-dependent shift; MUMPS LDL^T on
    # the fourth-order block only): exact Newton, so the same steps as shipped
    "fprime": (['solver.linear="gmres-fprime"'], []),
}

COLUMNS = ["config", "round", "status", "wall_process_s", "wall_s", "load_before", "load_after",
           "steps", "rejected", "newton_its", "factorisations", "lu_numeric_s", "solve_s",
           "residual_s", "jacobian_s", "energy_final", "n_pearls", "pearl_radii", "neck_radii",
           "keys", "options"]


def row_of(name, rnd, done, load_before):
    s = done.summary or {}
    timing = (s.get("timing") or {}).get("seconds", {})
    return dict(config=name, round=rnd, status=s.get("status", f"exit {done.returncode}"),
                wall_process_s=round(done.wall_process_s, 1), wall_s=round(s.get("wall_s", 0.0), 1),
                load_before=load_before, load_after=round(os.getloadavg()[0], 2),
                steps=s.get("steps"), rejected=s.get("rejected_steps"), newton_its=s.get("newton_its_total"),
                factorisations=s.get("jacobian_assemblies"),
                lu_numeric_s=round(timing.get("lu_numeric", 0.0), 1),
                solve_s=round(timing.get("triangular_solves", 0.0), 1),
                residual_s=round(timing.get("residual_assembly", 0.0), 1),
                jacobian_s=round(timing.get("jacobian_assembly", 0.0), 1),
                energy_final=s.get("energy_helfrich"), n_pearls=s.get("n_pearls"),
                pearl_radii=" ".join(f"{r:.3f}" for _, r in s.get("pearls", [])),
                neck_radii=" ".join(f"{r:.3f}" for _, r in s.get("necks", [])),
                keys=" ".join(CONFIGS[name][0]), options=" ".join(CONFIGS[name][1]))


def append(row):
    new = not CSV.exists()
    with open(CSV, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)


def run_rounds(names, rounds, first_round):
    for rnd in range(first_round, first_round + rounds):
        for name in names:  # alternately: A B, A B, ...
            sets, options = CONFIGS[name]
            run = study.Run(f"{name}-{rnd}", "tip-pearling", ["output.progress=false"] + list(sets),
                            RUNS / f"{name}-{rnd}", ranks=2, options=tuple(options))
            load = round(os.getloadavg()[0], 2)
            done = study.execute(run, capture=True, ok=None)
            append(row_of(name, rnd, done, load))
            print(json.dumps(row_of(name, rnd, done, load)), flush=True)


def floor_s(run_dir):
    """steps x (one residual + one triangular solve) at this run's measured cost per call."""
    s = study.read_summary(run_dir) or {}
    t = s.get("timing") or {}
    sec, calls = t.get("seconds", {}), t.get("calls", {})
    if not calls.get("residual_assembly") or not calls.get("triangular_solves"):
        return None
    per = sec["residual_assembly"] / calls["residual_assembly"] + sec["triangular_solves"] / calls["triangular_solves"]
    return s["steps"] * per


TIMES = (1e4, 1e5, 5e5, 1e6, 2e6, 3e6)


def energy_at(run_dir, times=TIMES):
    """The run's Helfrich energy interpolated (linearly in t) at ``times``, from history.csv."""
    try:
        rows = study.read_history(run_dir)
    except OSError:
        return None
    t = [float(r["t"]) for r in rows]
    e = [float(r["energy_helfrich"]) for r in rows]
    out = []
    for x in times:
        k = next((i for i, ti in enumerate(t) if ti >= x * (1 - 1e-12)), None)
        out.append(None if k is None or k == 0 else e[k - 1] + (e[k] - e[k - 1]) * (x - t[k - 1]) / (t[k] - t[k - 1]))
    return out


def energy_table(rows):
    """E(t) of every run relative to the shipped run of its round, at TIMES."""
    head = ["config", "round"] + [f"t = {x:.0e}" for x in TIMES]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ref = energy_at(RUNS / f"shipped-{r['ref_round']}")
        e = energy_at(RUNS / f"{r['config']}-{r['round']}")
        if ref is None or e is None:
            continue
        cells = [f"{(a - b) / b:+.1e}" if a is not None and b is not None else "—" for a, b in zip(e, ref)]
        out.append("| " + " | ".join([r["config"], r["round"]] + cells) + " |")
    return out


PRICED = ("lu_numeric", "triangular_solves", "residual_assembly", "jacobian_assembly")


def priced_s(run_dir, ref_dir):
    """The run's solver work at the reference run's cost per call (factorisation, triangular
    solve, residual, Jacobian): the wall time it would have taken under the reference's load."""
    s, ref = study.read_summary(run_dir) or {}, study.read_summary(ref_dir) or {}
    t, tr = s.get("timing") or {}, ref.get("timing") or {}
    if not t or not tr:
        return None
    unit = {k: tr["seconds"][k] / max(tr["calls"][k], 1) for k in PRICED}
    return sum(t["calls"][k] * unit[k] for k in PRICED)


def report():
    rows = list(csv.DictReader(open(CSV)))
    # the priced columns of runs whose folders are gone (runs/ is not committed): as last reported
    earlier = ({(r["config"], r["round"]): r for r in csv.DictReader(open(HERE / "compare.csv"))}
               if (HERE / "compare.csv").exists() else {})
    for r in rows:
        f = floor_s(RUNS / f"{r['config']}-{r['round']}")
        r["floor_s"] = "" if f is None else f"{f:.1f}"
        # prices: the shipped run of the same round (complete or not: its cost per call);
        # counts of the reference: a completed shipped run (they are the same every run)
        prices = RUNS / f"shipped-{r['round']}"
        done = [x for x in rows if x["config"] == "shipped" and x["status"] == "completed"
                and (RUNS / f"shipped-{x['round']}").exists()]
        p = priced_s(RUNS / f"{r['config']}-{r['round']}", prices)
        p0 = priced_s(RUNS / f"shipped-{done[0]['round']}", prices) if done else None
        ok = p is not None and p0 is not None and r["status"] == "completed"
        r["priced_s"] = f"{p:.1f}" if ok else ""
        r["priced_ratio"] = f"{p0 / p:.2f}" if ok else ""
        old = earlier.get((r["config"], r["round"]))
        if f is None and p is None and old:
            r.update({k: old.get(k, "") for k in ("floor_s", "priced_s", "priced_ratio")})
    # each run against the completed shipped run of its round, else against the first completed one
    complete = [r for r in rows if r["config"] == "shipped" and r["status"] == "completed"]
    shipped = {r["round"]: r for r in complete}
    for r in rows:
        r["ref_round"] = r["round"] if r["round"] in shipped else (complete[0]["round"] if complete else None)
    head = ["config", "round", "wall (s)", "× vs shipped", "load", "steps", "rejected", "Newton its",
            "LU", "LU numeric (s)", "floor (s)", "at shipped's prices (s)", "× at equal prices", "final E", "ΔE/E", "pearls", "radii", "necks"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ref = shipped.get(r["ref_round"])
        ok = r["status"] == "completed" and ref is not None
        ratio = f"{float(ref['wall_s']) / float(r['wall_s']):.2f}" if ok and ref["round"] == r["round"] else "—"
        de = (f"{(float(r['energy_final']) - float(ref['energy_final'])) / float(ref['energy_final']):+.1e}"
              if ok else "—")
        out.append("| " + " | ".join([r["config"], r["round"], r["wall_s"], ratio,
                                       f"{r['load_before']}→{r['load_after']}", r["steps"], r["rejected"],
                                       r["newton_its"], r["factorisations"], r["lu_numeric_s"], r["floor_s"], r["priced_s"], r["priced_ratio"],
                                       f"{float(r['energy_final']):.6g}" if r["energy_final"] else "—", de,
                                       r["n_pearls"], r["pearl_radii"], r["neck_radii"]]) + " |")
    out += ["", "Energy relative to the completed shipped run (of the same round if it has one), "
            "(E - E_shipped) / E_shipped:", ""]
    out += energy_table(rows)
    (HERE / "compare.md").write_text("\n".join(out) + "\n")
    study.write_csv(HERE / "compare.csv", rows)
    print("\n".join(out))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("configs", nargs="*", help=f"in the order run in each round: {', '.join(CONFIGS)}")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--first-round", type=int, default=1, help="label of the first round (continuing)")
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args()
    unknown = [c for c in a.configs if c not in CONFIGS]
    if unknown:
        ap.error(f"unknown configuration(s): {' '.join(unknown)}")
    if a.configs:
        run_rounds(a.configs, a.rounds, a.first_round)
    report()


if __name__ == "__main__":
    main()
