"""The paper's four results, each as a shipped scene run with one command; the table of paper
claims against our numbers, and the figures.

    ./run.sh py list >/dev/null && .venv/bin/python results/paper/paper.py [SCENE ...] [--ranks N]

Runs each scene with `mpirun -n N python -m dolfinx_pearl run SCENE` (N = 2 by default; the
energetics scene is serial and builds no mesh) into results/runs/paper/<scene>/ (not committed),
copies the small outputs (summary subset, PNGs, CSVs) to results/paper/<scene>/ and rewrites
results/paper/table.md from every summary present.  Extra `--set` style overrides can be given
per scene as SCENE:KEY=VALUE (e.g. tip-pearling:mesh.h=1 for the paper's resolution, which is
stored as tip-pearling@h1).
"""
import argparse
import csv
import json
import pathlib
import shutil

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parent / "runs" / "paper"
CONSTRAINTS = HERE.parent / "constraints"
SCENES = ["energetics", "onset", "tip-pearling", "inhomogeneous"]
KEEP = ["status", "steps", "t", "wall_s", "ranks", "unknowns_total", "peak_memory_mb",
        "energy_helfrich_initial", "energy_helfrich", "volume_drift", "area_drift", "rejected_steps",
        "newton_its_total", "n_pearls", "pearls", "necks", "min_neck_radius", "connected",
        "first_pearl_neck_ratio", "largest_pearl_radius", "smallest_pearl_radius",
        "pearl_size_ratio", "pearls_tip_first", "pearl_order", "tube_radius", "critical_c0",
        "critical_c0_continuum_exact", "config_at_critical"]


def plan(scene, sets, ranks):
    tag = scene + "".join(f"@{s.split('=')[0].split('.')[-1]}{s.split('=')[1]}" for s in sets)
    return study.Run(tag, scene, sets, RUNS / tag, ranks=ranks if scene != "energetics" else 1)


def keep(done):
    """The small outputs of a finished run (summary subset, PNGs, CSVs) into results/paper/<tag>/."""
    run, s = done.run, done.summary
    dest = HERE / run.name
    dest.mkdir(exist_ok=True)
    small = {k: s[k] for k in KEEP if k in s}
    small["command"] = " ".join(["./run.sh", "mpi", str(run.ranks)] if run.ranks > 1 else ["./run.sh", "py"]) \
        + f" run {run.scene}" + "".join(f" --set {x}" for x in run.sets)
    small["mesh_h"] = s.get("parameters", {}).get("mesh", {}).get("h")
    (dest / "summary.json").write_text(json.dumps(small, indent=1))
    for f in run.out.iterdir():
        if f.suffix in (".png", ".csv") and f.name != "history.csv":
            shutil.copy(f, dest / f.name)
    if (run.out / "history.csv").exists():
        shutil.copy(run.out / "history.csv", dest / "history.csv")


def fmt(x, spec=".3g"):
    return "–" if x is None else format(x, spec)


def constrained_rows(scene, paper):
    """The scene's constrained variants (results/constraints/constraints.csv: closed tube with
    exact area and volume, C0 V/A held; the local constraint), beside the present run."""
    path = CONSTRAINTS / "constraints.csv"
    if not path.exists():
        return []
    out = []
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["variant"] == "present" or not r["run"].startswith(scene + "-"):
                continue
            f3 = lambda k, spec=".3g": fmt(float(r[k]) if r[k] not in ("", "None") else None, spec)  # noqa: E731
            ours = (f"{r['n_pearls']} pearls (radii {r['pearl_radii'] or '–'}, necks {r['neck_radii'] or '–'}, "
                    f"from the tip first: {r['tip_first']}), size ratio {f3('pearl_size_ratio')}, "
                    f"first pearl/neck {f3('first_pearl_neck_ratio')}; 𝖢₀V/A {f3('c0_lambda_initial', '.4f')} → "
                    f"{f3('c0_lambda_final', '.4f')}, area drift {f3('area_drift_max', '.1e')}, E/E₀ {f3('energy_ratio')}")
            out.append(f"| {r['run']} ({r['status']}, t = {f3('t')}) | {paper} | {ours} | "
                       f"`results/constraints/constraints.py` | {fmt(float(r['wall_s']), '.0f')}, "
                       f"{r['ranks']} | {r['mesh_h']} |")
    return out


def table():
    rows = ["| result | paper | ours | command | wall (s) | mesh h / unknowns |", "|---|---|---|---|---|---|"]
    for d in sorted(p for p in HERE.iterdir() if (p / "summary.json").exists()):
        s = json.loads((d / "summary.json").read_text())
        name = d.name
        wall = fmt(s.get("wall_s"), ".0f")
        size = f"{s.get('mesh_h')} / {s.get('unknowns_total')}" if s.get("unknowns_total") else "no mesh"
        if name.startswith("energetics"):
            c = s["critical_c0"]
            paper = "𝖢₀ᶜ(N=8) ≈ 1.06 (Fig. 4c: ΔE changes sign near 𝖢₀ − 2/3 ≈ 0.4)"
            ours = (f"𝖢₀ᶜ = {c['paper']:.4f} (small spheres at zero energy, integer count), "
                    f"{c['optimised']:.4f} (radius optimised), {c['continuum']:.4f} (continuous count)")
        elif name.startswith("onset"):
            paper = "first pearl / neck radius ≈ 3 at 𝖢₀λ = 0.48"
            ours = (f"ratio {fmt(s.get('first_pearl_neck_ratio'))}; {s.get('n_pearls')} pearl(s), "
                    f"smallest neck {fmt(s.get('min_neck_radius'))} (tube r₀ {fmt(s.get('tube_radius'))})")
        elif name.startswith("tip-pearling"):
            paper = "pearls one by one from the tip, necks open (𝖢₀λ = 0.68)"
            ours = (f"{s.get('n_pearls')} pearls, tip first: {s.get('pearls_tip_first')}, "
                    f"connected: {s.get('connected')}, smallest neck {fmt(s.get('min_neck_radius'))}")
        elif name.startswith("inhomogeneous"):
            paper = "small pearls attached to a larger one (𝖢₀λ = 1.1)"
            ours = (f"{s.get('n_pearls')} pearls, largest/smallest radius "
                    f"{fmt(s.get('pearl_size_ratio'))}, connected: {s.get('connected')}")
        else:
            continue
        rows.append(f"| {name} ({s.get('status')}) | {paper} | {ours} | `{s['command']}` | {wall} | {size} |")
        if "@" not in name:
            rows.extend(constrained_rows(name, paper))
    (HERE / "table.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scenes", nargs="*", default=SCENES)
    ap.add_argument("--ranks", type=int, default=2)
    a = study.arguments(ap)
    runs = [plan(scene, sets, a.ranks) for scene, *sets in (item.split(":") for item in a.scenes)]
    for done in study.run_all(runs, reuse=(), capture=False, ok=None):  # a failed run is a result too
        keep(done)
    table()


if __name__ == "__main__":
    main()
