"""The paper's tip-pearling (and inhomogeneous) scene with Stokes flow, side by side with the
diffusive run of the same scene (issue 16 section 4).

    ./run.sh exec python results/flow/scenes_flow.py run --scene tip [--runs diffusive stokes inextensible] [--ranks N] [--dry-run]
    ./run.sh exec python results/flow/scenes_flow.py report --scene tip     # CSV, JSON, PNG from the run folders

A smaller tube of the same physics as the shipped scene (README here: the shipped r0 = 13 at
h = eps/2 is ~240k unknowns with flow, out of reach on this shared machine): C0 lambda = 0.68
(tip) or 1.1 (inhomogeneous), eps = 1, the scene's base (a lipid reservoir, or open), no-flux
walls (free-slip for the flow), the same time control in every run (local error of phi per
step <= time.tol).  The runs:

* diffusive: the scene as it is (M = 1): d phi/dt = M lap mu, time in lambda^2/M only;
* stokes: phi advected by the Stokes flow of eta = 1 driven by the membrane force, M = 1e-2
  (the diffusive channel; why this value: README), the profile relaxed at M = 1
  (initial.relax_mobility); time in units of eta r0^3/kappa;
* inextensible: stokes with the local inextensibility tension (model.inextensible).

The flow runs keep the velocity in fields.xdmf (output.fields) for rendering.  ``report``
analyses every stored step of each run (postprocess.analyse_run: the phi = 0 contour's r(z),
pearls and necks ordered from the tip) and writes scenes_flow_<scene>.csv (one row per run and
step: pearl count, pearl and neck radii, time in the scene's units, in lambda^2/M and, with
flow, in eta r0^3/kappa), scenes_flow_<scene>.json (the summary numbers) and
scenes_flow_<scene>.png (r(z) at matched stages; pearl count against time).
"""
import argparse
import json
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"  # not committed (fields.h5): .gitignore
FLOW_MOBILITY = 1e-2
SCENES = {
    # results/3d/crosscheck.py's small tip-pearling tube (r0 = 5, tip 10 from the end wall, as
    # in the shipped scene), its side wall moved out to 4 r0 for the flow
    "tip": ("tip-pearling", {
        "geometry.radius": 5.0, "geometry.length": 50.0, "geometry.domain_length": 60.0,
        "geometry.domain_radius": 20.0, "geometry.fine_radius": 9.0, "mesh.h": 0.5,
        "mesh.h_far": 2.0, "time.dt": 0.1, "time.t_end": 3000.0}),
    # the shipped inhomogeneous scene halved (r0 = 5, tube 85, domain 100 x 20): C0 lambda = 1.1,
    # open base
    "inhomogeneous": ("inhomogeneous", {
        "geometry.radius": 5.0, "geometry.length": 85.0, "geometry.domain_length": 100.0,
        "geometry.domain_radius": 20.0, "geometry.fine_radius": 9.0, "mesh.h": 0.5,
        "mesh.h_far": 2.0, "time.dt": 0.1, "time.t_end": 3000.0}),
}
COMMON = {"time.adaptive": "error", "output.progress": False}
FLOW = {"model.flow": "stokes", "model.viscosity": 1.0, "model.mobility": FLOW_MOBILITY,
        "initial.relax_mobility": 1.0, "output.fields": ["phi", "velocity"]}
VARIANTS = {"diffusive": {}, "stokes": FLOW, "inextensible": dict(FLOW, **{"model.inextensible": True})}


def planned(scene_key, names, ranks, extra, tag=""):
    scene, sets = SCENES[scene_key]
    label = {name: f"{scene_key}-{name}" + (f"-{tag}" if tag else "") for name in names}
    return [study.Run(label[name], scene, dict(sets, **COMMON, **VARIANTS[name], **extra.get(name, {})),
                      RUNS / label[name], ranks=ranks) for name in names]


def cmd_run(args):
    extra = {}
    for item in args.set or []:  # NAME:KEY=VALUE, e.g. stokes:time.t_end=500
        name, kv = item.split(":", 1)
        key, value = kv.split("=", 1)
        extra.setdefault(name, {})[key] = json.loads(value)
    for done in study.run_all(planned(args.scene, args.runs, args.ranks, extra, args.tag), ok=(0, 1)):
        s = done.summary or {}
        print(done.run.name, s.get("status"), s.get("steps"), s.get("t"), s.get("wall_s"), s.get("unknowns_total"))


# -- report -------------------------------------------------------------------------------
def analysed(run_dir):
    """(summary, [(t, profile, pearl analysis)]) of a run folder, every stored step."""
    from dolfinx_pearl import postprocess
    summary = json.loads((run_dir / "summary.json").read_text())
    _, _, profiles, snaps = postprocess.analyse_run(run_dir)
    return summary, [(pa.t, prof, pa) for prof, pa in zip(profiles, snaps)]


def time_units(summary):
    """The scene's time in lambda^2/M (lambda = V/A at t = 0) and, with flow, eta r0^3/kappa."""
    model, r0 = summary["parameters"]["model"], summary["parameters"]["geometry"]["radius"]
    paper = summary["paper_units"]["time_unit"]
    viscous = model["viscosity"] * r0 ** 3 if model["flow"] == "stokes" else None  # kappa = 1
    return paper, viscous


def rows_of(name, summary, frames):
    paper, viscous = time_units(summary)
    rows = []
    for t, _, pa in frames:
        rows.append(dict(run=name, t=t, t_paper=t / paper, t_viscous=t / viscous if viscous else "",
                         n_pearls=pa.n_pearls, connected=pa.connected,
                         pearl_radii=" ".join(f"{r:.3f}" for _, r in pa.pearls),
                         pearl_z=" ".join(f"{z:.2f}" for z, _ in pa.pearls),
                         neck_radii=" ".join(f"{r:.3f}" for _, r in pa.necks),
                         neck_z=" ".join(f"{z:.2f}" for z, _ in pa.necks),
                         min_neck=pa.min_neck_radius if pa.min_neck_radius is not None else "",
                         z_tip=pa.z_tip))
    return rows


def stages(frames, most, neck):
    """Frame indices of the matched stages: the first frame with k pearls (k = 1 .. most), the
    first whose narrowest neck is <= ``neck``, the first with a pinched neck, and the last."""
    out = {}
    for k in range(1, most + 1):
        hit = [i for i, (_, _, pa) in enumerate(frames) if pa.n_pearls >= k]
        if hit:
            out[f"{k} pearl{'s' if k > 1 else ''}"] = hit[0]
    narrow = [i for i, (_, _, pa) in enumerate(frames) if pa.min_neck_radius is not None and pa.min_neck_radius <= neck]
    if narrow and neck > 0:  # (0: a run ended pinched; the first pinch is its own stage)
        out[f"narrowest neck <= {neck:.2f}"] = narrow[0]
    pinched = [i for i, (_, _, pa) in enumerate(frames) if pa.gaps]
    if pinched:
        out["first pinch"] = pinched[0]
    out["end"] = len(frames) - 1
    return out


def numbers(name, summary, frames):
    from dolfinx_pearl import analysis
    paper, viscous = time_units(summary)
    order = analysis.pearl_order([pa for _, _, pa in frames])
    last = frames[-1][2]
    pinched = [t for t, _, pa in frames if pa.gaps]
    times = [t for t, _, _ in frames]

    def both(t):  # a time in the three units, and the stored step before it (first seen after it)
        if t is None:
            return None
        before = max((s for s in times if s < t), default=None)
        return dict(t=t, t_paper=t / paper, t_viscous=t / viscous if viscous else None, after=before,
                    after_paper=before / paper if before is not None else None,
                    after_viscous=before / viscous if viscous and before is not None else None)
    return dict(
        run=name, status=summary["status"], steps=summary["steps"], wall_s=summary["wall_s"],
        unknowns=summary.get("unknowns_total"), ranks=summary["ranks"],
        mobility=summary["parameters"]["model"]["mobility"], lambda_=summary["paper_units"]["lambda"],
        time_unit_paper=paper, time_unit_viscous=viscous,
        appeared=[dict(both(t), z=z, from_tip=d) for t, z, d in order.appeared], tip_first=order.tip_first,
        first_pinch=both(pinched[0] if pinched else None),
        before_pinch=before_pinch(frames, pinched, both),
        end=dict(both(frames[-1][0]), n_pearls=last.n_pearls, pearls=last.pearls, necks=last.necks,
                 connected=last.connected, gaps=last.gaps),
        energy_helfrich=[summary.get("energy_helfrich_initial"), summary.get("energy_helfrich")])


def before_pinch(frames, pinched, both):
    """The pearls and necks at the last stored step before the first pinch (None without one),
    with the largest / smallest pearl radius (the inhomogeneous scene's size gradient)."""
    if not pinched:
        return None
    t, _, pa = [f for f in frames if f[0] < pinched[0]][-1]
    radii = [r for _, r in pa.pearls]
    return dict(both(t), pearls=pa.pearls, necks=pa.necks,
                size_ratio=max(radii) / min(radii) if radii else None)


def cmd_report(args):
    done = {}  # label (variant, or variant-tag for the checks) -> (summary, frames)
    for run_dir in sorted(RUNS.glob(f"{args.scene}-*")):
        label = run_dir.name[len(args.scene) + 1:]
        status = (study.read_summary(run_dir) or {}).get("status")
        if label.split("-")[0] in VARIANTS and status in ("completed", "failed", "interrupted"):
            done[label] = analysed(run_dir)
        elif label.split("-")[0] in VARIANTS:
            print(f"{run_dir.name}: {status or 'no summary'}, left out")
    if not done:
        raise SystemExit(f"no runs of {args.scene} under {RUNS}")
    rows = [r for name, (s, fr) in done.items() for r in rows_of(name, s, fr)]
    study.write_csv(HERE / f"scenes_flow_{args.scene}.csv", rows)
    report = {name: numbers(name, s, fr) for name, (s, fr) in done.items()}
    (HERE / f"scenes_flow_{args.scene}.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    print(json.dumps(report, indent=1, default=float))
    plot(args.scene, {name: d for name, d in done.items() if name in VARIANTS})


def plot(scene_key, done):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    most = max(max(pa.n_pearls for _, _, pa in fr) for _, fr in done.values())
    # the narrowest neck every run reaches: the largest of their final ones
    neck = max(fr[-1][2].min_neck_radius or 0.0 for _, fr in done.values())
    names = []
    for _, fr in done.values():
        names += [n for n in stages(fr, most, neck) if n not in names]
    fig, axes = plt.subplots(len(names) + 1, 1, figsize=(8, 2.0 * (len(names) + 1) + 0.5))
    colours = {"diffusive": "C0", "stokes": "C3", "inextensible": "C2"}
    for ax, stage in zip(axes, names):
        for name, (s, fr) in done.items():
            i = stages(fr, most, neck).get(stage)
            if i is None:
                continue
            t, prof, pa = fr[i]
            paper, viscous = time_units(s)
            when = f"t = {t / viscous:.3g} ηr₀³/κ" if viscous else f"t = {t / paper:.3g} λ²/M"
            ax.add_collection(LineCollection(prof.segments, colors=colours[name], lw=1.2))
            ax.plot([], [], "-", color=colours[name], label=f"{name}: {when}, {pa.n_pearls} pearls")
        ax.autoscale_view()
        ax.set_title(stage, fontsize=9, loc="left")
        ax.set_aspect("equal")
        ax.set_ylim(0, None)
        ax.set_ylabel("r")
        ax.legend(fontsize=7, loc="upper left")
    ax = axes[-1]
    for name, (s, fr) in done.items():
        paper, viscous = time_units(s)
        t = np.array([f[0] for f in fr]) / (viscous or paper)
        ax.step(t, [pa.n_pearls for _, _, pa in fr], where="post", color=colours[name],
                label=f"{name} (t in {'ηr₀³/κ' if viscous else 'λ²/M'})")
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_xlabel("t (each run in its own unit)")
    ax.set_ylabel("pearls")
    ax.legend(fontsize=7)
    axes[-2].set_xlabel("z")
    scene, _ = SCENES[scene_key]
    fig.suptitle(f"{scene} (r₀ = 5, ε = 1, h = ε/2): diffusive against Stokes flow", fontsize=10)
    fig.tight_layout()
    fig.savefig(HERE / f"scenes_flow_{scene_key}.png", dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--scene", choices=list(SCENES), default="tip")
    r.add_argument("--runs", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    r.add_argument("--ranks", type=int, default=1)
    r.add_argument("--set", action="append", metavar="RUN:KEY=JSON",
                   help="one run's extra scene key, e.g. stokes:time.t_end=500")
    r.add_argument("--tag", default="", help="suffix of the run folders (a check's variant, e.g. tol1e-2)")
    r.add_argument("--dry-run", action="store_true")
    p = sub.add_parser("report")
    p.add_argument("--scene", choices=list(SCENES), default="tip")
    args = ap.parse_args()
    study.DRY_RUN = getattr(args, "dry_run", False)
    {"run": cmd_run, "report": cmd_report}[args.cmd](args)


if __name__ == "__main__":
    main()
