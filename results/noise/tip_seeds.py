"""The full tip-pearling scene (r0 = 13, 190 long, C0 lambda = 0.68, t_end = 3e6) with thermal
noise: ten seeds at one kT against the deterministic run, at the paper's h = eps, plus a pilot
over kT and a few seeds at the default h = eps/2 (issue 14 section 2).

    .venv/bin/python results/noise/tip_seeds.py [--only GLOB ...] [--report] [--dry-run]

Each run is the shipped scene with ``time.scheme = be``, ``time.adaptive = newton`` (dt spans
1 ... 1e5 here: the noise's per-step covariance scales with the step's own dt, noise.py),
``model.kT``, ``initial.seed``, no XDMF fields.  Finished runs are skipped (resumable); ``--only``
runs just the named cases (fnmatch patterns on the names below, to run parts side by side);
``--report`` runs nothing and tabulates whatever has finished.  (The h = eps/2 cases, FINE_SEEDS
beside their deterministic run, were planned but not run in the first session: about 4x a seed
at h = eps; a plain run of the script adds them.)  Writes tip_seeds.csv (one row per
pearl of each run), tip_seeds_runs.csv (one row per run) and tip_seeds.png.

The energy before a pearl: each pearl's appearance row i (pearl_order's time), the rise of the
Helfrich energy over the WINDOW steps before it, max E - E(start) (tip_activation.rise), against
the same rise over every WINDOW-step window of the run that contains no pearl appearance (what
the noise alone does: its "heating"), as the median and the maximum of those windows.  With the
adaptive dt the steps are near-uniform in log t, so a window of WINDOW steps covers a similar
fraction of t everywhere.  The noise's heating is also read against the deterministic run:
E(t) - E_det(t) at the same t (interpolated in log t).
"""
import argparse
import fnmatch
import pathlib

import numpy as np

from dolfinx_pearl import study
from tip_activation import history, rise, row_of  # the tiny-tube study's readers (same folder)

HERE = pathlib.Path(__file__).parent
RUNS = HERE.parent / "runs" / "noise-tip-seeds"
SCENE = "tip-pearling"
WINDOW = 5          # steps before a pearl's appearance
MATCH = 15.0        # a sighting within this of a final pearl's z is that pearl (spacing ~55)
KT = 0.01           # the ten seeds' kT (chosen by the pilot, README)
PILOT = [(0.01, 1), (0.01, 2), (0.03, 1), (0.03, 2), (0.1, 1)]
T_END_NOISE = 1.0e6  # the noisy runs' t_end (the deterministic one: the scene's 3e6)
T_END_HOT = 1.0e5    # the kT = 0.1 pilot's: does the tube pearl all along from the first steps?
SEEDS = range(1, 11)
FINE_SEEDS = (1, 2)  # at h = eps/2 beside their deterministic run


def plan(kT, seed, h):
    name = f"h{h:g}-det" if kT == 0 else f"h{h:g}-kT{kT:g}-s{seed}"
    sets = [f"mesh.h={h}", "time.scheme=be", "time.adaptive=newton", "output.fields=[]",
            "output.progress=false", f"model.kT={kT}", f"initial.seed={seed}"]
    if kT:  # the deterministic pearls all appear by t = 2.7e5; with noise dt stays ~1e4 (Newton)
        sets.append(f"time.t_end={T_END_HOT if kT >= 0.1 else T_END_NOISE:g}")
    return study.Run(name, SCENE, sets, RUNS / name)


def cases():
    """(kT, seed, h) of every run, in the order they are run."""
    out = [(0.0, 1, 1.0)] + [(kT, s, 1.0) for kT, s in PILOT]
    out += [(KT, s, 1.0) for s in SEEDS if (KT, s) not in PILOT]
    out += [(0.0, 1, 0.5)] + [(KT, s, 0.5) for s in FINE_SEEDS]
    return out


def energy_at(hist, t):
    """E at time t, linear in log t between rows (None outside the run)."""
    ts = np.array([r["t"] for r in hist])
    es = np.array([r["energy_helfrich"] for r in hist])
    if t <= 0 or t > ts[-1] or len(ts) < 2:
        return None
    return float(np.interp(np.log(t), np.log(ts[1:]), es[1:])) if t >= ts[1] else float(es[0])


def persistent_times(hist, n):
    """For k = 1..n: the first t from which the analysis counts >= k pearls at every later row
    (the noise makes a pearl near the detection threshold flicker in and out of the count)."""
    counts = [int(r["n_pearls"] or 0) for r in hist]
    out = []
    for k in range(1, n + 1):
        later = [i for i in range(len(counts)) if all(c >= k for c in counts[i:])]
        out.append(hist[later[0]]["t"] if later else None)
    return out


def quiet_rises(energies, event_rows, times=None, near=None):
    """The WINDOW-step rise over every window of the run that holds no pearl appearance (with
    ``near``: only the windows ending within a factor 3 of that time -- similar dt, as the
    noise's kick per step and backward Euler's damping of the fast modes both depend on dt)."""
    return [rise(energies, j, WINDOW) for j in range(WINDOW, len(energies))
            if not any(j - WINDOW < i <= j for i in event_rows)
            and (near is None or near / 3 <= times[j] <= 3 * near)]


def climb(energies, end, window=WINDOW):
    """The largest upward excursion max_{j <= k} E_k - E_j over the ``window`` steps up to row
    ``end`` (a rise that stays below the window's first value counts too, unlike ``rise``)."""
    e = energies[max(end - window, 0):end + 1]
    return max(e[k] - min(e[:k + 1]) for k in range(len(e)))


def rising_steps(energies, hist, end, window=WINDOW):
    """(steps with E up, of which on a step shorter than the previous) in the window to ``end``."""
    steps = [n for n in range(max(end - window, 1) + 1, end + 1) if energies[n] > energies[n - 1]]
    return len(steps), sum(hist[n]["dt"] < hist[n - 1]["dt"] for n in steps)


def median_or_none(values):
    return float(np.median(values)) if values else None


def match_final(appeared, finals):
    """For each sighting (t, z, d): the index (1 = tip) of the final pearl within MATCH of its z,
    or None (a transient bulge: the noise's, gone by the end)."""
    out = []
    for t, z, d in appeared:
        dist = [abs(z - zf) for zf, _ in finals]
        out.append(int(np.argmin(dist)) + 1 if dist and min(dist) < MATCH else None)
    return out


def analyse(kT, seed, h, done, det):  # long: one row per run and per sighting, every column named
    """(the run's row, its sightings' rows, its energy curve) from a finished run."""
    s, hist = done.summary, history(done.run.out)
    appeared = s["pearl_order"]["appeared"] if s.get("pearl_order") else []
    finals = s.get("pearls") or []  # (z, r) from the tip
    energies, times = [r["energy_helfrich"] for r in hist], [r["t"] for r in hist]
    event_rows = [row_of(hist, a[0]) for a in appeared]
    matched = match_final(appeared, finals)
    first_of = {k: j for j, k in reversed(list(enumerate(matched))) if k is not None}
    quiet = quiet_rises(energies, event_rows)
    quiet_climbs = [climb(energies, j) for j in range(WINDOW, len(energies))
                    if not any(j - WINDOW < i <= j for i in event_rows)]
    base = dict(h=h, kT=kT, seed=seed if kT else "", status=s["status"],
                reason=s.get("reason", s.get("error", "")))
    pearls, held = [], persistent_times(hist, len(finals))
    for j, ((t, z, d), i) in enumerate(zip(appeared, event_rows)):
        e_det = energy_at(det, t) if det else None
        up = rise(energies, i, WINDOW)
        pearls.append(dict(base, sighting=j + 1, t=t, z=z, distance_from_tip=d,
                           final_pearl=matched[j] or "", first_sighting=first_of.get(matched[j]) == j,
                           dt_at=hist[i]["dt"], window_t=t - hist[max(i - WINDOW, 0)]["t"],
                           rise_before=up, change_before=energies[i] - energies[max(i - WINDOW, 0)],
                           quiet_rise_median=median_or_none(quiet),
                           quiet_rise_median_near=median_or_none(quiet_rises(energies, event_rows, times, t)),
                           quiet_rising=float(np.mean(np.array(quiet) > 0)) if quiet else None,
                           climb_before=climb(energies, i),
                           quiet_climb_median=median_or_none(quiet_climbs),
                           quiet_climb_positive_median=median_or_none([c for c in quiet_climbs if c > 0]),
                           quiet_climbing=float(np.mean(np.array(quiet_climbs) > 0)) if quiet_climbs else None,
                           rising_steps_before=rising_steps(energies, hist, i)[0],
                           rising_on_shorter_dt=rising_steps(energies, hist, i)[1],
                           rejected_before=hist[i]["rejected_steps"] - hist[max(i - WINDOW, 0)]["rejected_steps"],
                           # where the pre-pearl rise falls among the quiet windows' (0.5: typical)
                           rise_percentile=float(np.mean(np.array(quiet) < up)) if quiet else None,
                           energy_at=energies[i],
                           heating=energies[i] - e_det if e_det is not None else 0.0))
    # the final pearls, from the tip: when each was first seen where it ends
    t_final = [appeared[first_of[k]][0] if k in first_of else None for k in range(1, len(finals) + 1)]
    seen = [t for t in t_final if t is not None]
    run = dict(base, steps=s.get("steps"), t_end=s.get("t"), n_pearls=s.get("n_pearls"),
               tip_first_sightings=s.get("pearls_tip_first"),
               tip_first=len(seen) == len(finals) > 0 and seen == sorted(seen),
               first_pearl_t=appeared[0][0] if appeared else None,
               first_pearl_distance=appeared[0][2] if appeared else None,
               final_pearl_times=" ".join(f"{t:.3g}" if t else "-" for t in t_final),
               held_times=" ".join(f"{t:.3g}" if t else "-" for t in held),
               sightings=len(appeared), transient=sum(m is None for m in matched),
               count_flips=sum(a["n_pearls"] != b["n_pearls"] for a, b in zip(hist, hist[1:])),
               final_z=" ".join(f"{z:.0f}" for z, _ in finals),
               radii=" ".join(f"{r:.1f}" for _, r in finals),
               min_neck=s.get("min_neck_radius"), connected=s.get("connected"),
               energy_initial=s.get("energy_helfrich_initial"),
               energy_at_1e6=energy_at(hist, 1.0e6), energy_end=s.get("energy_helfrich"),
               energy_rises=sum(b > a for a, b in zip(energies, energies[1:])),
               # ... of which on a step shorter than the one before (after a rejection): less
               # damping of the fast modes, backward Euler's factor 2/(2 + lambda dt) nearer 1
               rises_on_shorter_dt=sum(energies[n] > energies[n - 1] and hist[n]["dt"] < hist[n - 1]["dt"]
                                       for n in range(2, len(hist))),
               largest_rise=max([0.0] + [b - a for a, b in zip(energies[1:], energies[2:])]),
               heating_t1=energies[1] - det[1]["energy_helfrich"] if det else 0.0,
               heating_t1e3=energy_at(hist, 1e3) - energy_at(det, 1e3) if det else 0.0,
               rejected_steps=s.get("rejected_steps"), wall_s=s.get("wall_s"))
    return run, pearls, (times, energies, [a[0] for a in appeared], t_final)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--only", nargs="*", help="fnmatch patterns: run only these cases")
    parser.add_argument("--report", action="store_true", help="run nothing, tabulate what finished")
    args = study.arguments(parser)
    todo = [c for c in cases() if not args.report and
            (not args.only or any(fnmatch.fnmatch(plan(*c).name, p) for p in args.only))]
    # a failed run is an outcome (reported, not rerun); a timed-out or crashed one reruns
    study.run_all((plan(*c) for c in todo), reuse=("completed", "failed"), ok=(0, 1))
    runs, pearls, curves = [], [], {}
    dets = {}
    for c in cases():
        summary = study.read_summary(plan(*c).out)
        if summary is None or summary.get("status") not in ("completed", "failed"):
            continue
        done = study.Done(plan(*c), summary, None, None)
        run, rows, curve = analyse(*c, done, dets.get(c[2]))
        if c[0] == 0:
            dets[c[2]] = history(done.run.out)
        runs.append(run)
        pearls += rows
        curves[c] = curve
        print(run, flush=True)
    if runs:
        study.write_csv(HERE / "tip_seeds_runs.csv", runs)
    if pearls:
        study.write_csv(HERE / "tip_seeds.csv", pearls)
    if curves:
        plot(curves)
    if runs:
        (HERE / "tip_seeds.md").write_text(table(runs, pearls))


def _g(x, fmt="{:.3g}"):
    return "–" if x in (None, "") else fmt.format(x)


def table(runs, pearls):  # long: the per-run table and the pooled statistics, one markdown page
    """The README's table: one line per run, then the pooled numbers per (h, kT)."""
    lines = ["| h | kT | seed | status | final pearls z (from the tip) | first seen there, t (tip → base) | "
             "tip first (final / all sightings) | transient bulges | radii | min neck | E(1e6) | "
             "E(1e3) − E_det | steps (rejected) |", "|" + "---|" * 13]
    for r in runs:
        lines.append(f"| {r['h']:g} | {r['kT']:g} | {r['seed']} | {r['status']} | {r['final_z']} | "
                     f"{r['final_pearl_times']} | {r['tip_first']} / {r['tip_first_sightings']} | "
                     f"{r['transient']} | {r['radii']} | {_g(r['min_neck'])} | {_g(r['energy_at_1e6'])} | "
                     f"{_g(r['heating_t1e3'])} | {r['steps']} ({r['rejected_steps']}) |")
    lines.append("")
    for h, kT in sorted({(r["h"], r["kT"]) for r in runs}):
        group = [r for r in runs if (r["h"], r["kT"]) == (h, kT)]
        ev = [p for p in pearls if (p["h"], p["kT"]) == (h, kT)]
        first = [r["first_pearl_t"] for r in group if r["first_pearl_t"]]
        firsts = [p for p in ev if p["first_sighting"]]
        quiet = [p["quiet_climbing"] for p in ev if p["quiet_climbing"] is not None]
        by_pearl = {k: sorted(p["t"] for p in firsts if p["final_pearl"] == k) for k in (1, 2, 3)}
        lines.append(
            f"* h = {h:g}, kT = {kT:g}: {len(group)} runs, {sum(r['status'] == 'completed' for r in group)} "
            f"completed; final pearls tip first in {sum(bool(r['tip_first']) for r in group)}/{len(group)} "
            f"(every sighting tip first: {sum(bool(r['tip_first_sightings']) for r in group)}/{len(group)}); "
            f"first pearl t = {_g(min(first) if first else None)} … {_g(max(first) if first else None)} "
            f"(median {_g(float(np.median(first)) if first else None)}); pearl k first seen at its place, "
            f"median [min, max]: " + "; ".join(
                f"{k}: {_g(float(np.median(v)))} [{_g(v[0])}, {_g(v[-1])}]" for k, v in by_pearl.items() if v)
            + f". Windows of {WINDOW} steps before a final pearl's first sighting with any energy climb: "
            f"{sum(p['climb_before'] > 0 for p in firsts)}/{len(firsts)} "
            f"(in {sum(p['rising_on_shorter_dt'] > 0 for p in firsts)} of them a rising step was shorter than "
            f"the one before, after a rejection); quiet windows (no sighting) with a climb: "
            f"{_g(float(np.mean(quiet)) if quiet else None, '{:.0%}')} (mean over runs); "
            f"climbs before a pearl: {' '.join(_g(p['climb_before']) for p in firsts if p['climb_before'] > 0) or 'none'}"
            f" against a median nonzero quiet climb of {_g(median_or_none([p['quiet_climb_positive_median'] for p in firsts if p['quiet_climb_positive_median'] is not None]))}.")
    return "\n".join(lines) + "\n"


def plot(curves):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, cx, bx) = plt.subplots(1, 3, figsize=(15, 4.6), gridspec_kw=dict(width_ratios=[3, 2, 2]))
    det = curves.get((0.0, 1, 1.0))
    for (kT, seed, h), (t, e, sightings, t_final) in curves.items():
        if h != 1.0 or kT not in (0.0, KT):
            continue
        style = dict(color="k", lw=2, zorder=3) if kT == 0 else dict(lw=0.8, alpha=0.8)
        line, = ax.plot(t[1:], e[1:], label="deterministic" if kT == 0 else None, **style)
        firsts = [x for x in t_final if x is not None]
        ax.plot(firsts, np.interp(firsts, t, e), "o", ms=4, color=line.get_color(), zorder=4)
        others = [x for x in sightings if x not in firsts]
        ax.plot(others, np.interp(others, t, e), "x", ms=4, color=line.get_color(), zorder=4)
    ax.set_xscale("log")
    ax.set_xlim(1e2, 3e6)
    ax.set_xlabel("t")
    ax.set_ylabel("Helfrich energy (kappa = 1)")
    ax.set_title(f"h = eps, kT = {KT:g}, seeds 1-{len(SEEDS)} (o: a final pearl first seen, "
                 "x: a transient bulge)", fontsize=9)
    ax.legend()
    # the noise's heating: E - E_det at the same t, before either run has a pearl
    for (kT, seed, h), (t, e, sightings, t_final) in curves.items():
        if h != 1.0 or kT == 0 or det is None:
            continue
        before = [n for n in range(1, len(t)) if t[n] < min(sightings + det[2] + [t[-1]])]
        cx.plot([t[n] for n in before], [e[n] - np.interp(t[n], det[0], det[1]) for n in before],
                color={0.01: "C0", 0.03: "C1", 0.1: "C3"}.get(kT, "C4"), lw=0.8,
                label=f"kT = {kT:g}" if seed == 1 else None)
    cx.set_xscale("log")
    cx.set_yscale("log")
    cx.set_xlabel("t (before the first pearl)")
    cx.set_ylabel("E - E_deterministic")
    cx.set_title("heating by the noise; dt grows ~ t/3", fontsize=9)
    cx.legend(fontsize=8)
    labels, y = [], 0
    for (kT, seed, h), (t, e, sightings, t_final) in sorted(curves.items()):
        if h != 1.0:
            continue
        for k, tk in enumerate(t_final, 1):
            if tk is not None:
                bx.plot(tk, y, "o^sv"[min(k, 4) - 1], color=f"C{k - 1}", ms=6,
                        label=f"pearl {k} from the tip" if y == 0 else None)
        labels.append("deterministic" if kT == 0 else f"kT {kT:g} s{seed}")
        y += 1
    bx.set_yticks(range(len(labels)), labels, fontsize=7)
    bx.invert_yaxis()
    bx.set_xscale("log")
    bx.set_xlabel("first seen at its final place (t, h = eps)")
    bx.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(HERE / "tip_seeds.png", dpi=120)


if __name__ == "__main__":
    main()
