"""Plots, observed orders and the headline of work_precision.csv (run by work_precision.py;
runs alone too: .venv/bin/python results/work-precision/report.py)."""
import csv
import json
import math
import pathlib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
METRICS = [("err_l2", "L2 error of phi"), ("err_energy", "relative energy error"),
           ("err_profile", "max |r(z) - r_ref(z)|")]


def load():
    with open(HERE / "work_precision.csv") as f:
        rows = [r for r in csv.DictReader(f)]
    out = []
    for r in rows:
        for k in ("h", "dt", "wall_steps_s", "wall_process_s", "energy", "err_l2", "err_energy",
                  "err_profile", "terr_l2", "terr_energy", "terr_profile"):
            r[k] = float(r[k]) if r.get(k) not in ("", None) else None
        for k in ("steps", "newton_its", "linear_its"):
            r[k] = int(float(r[k]))
        out.append(r)
    return out


def slope(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def main():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in load() if r["method"] != "reference" and r["err_l2"] is not None]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    style = {m: s for m, s in zip(methods, ["o-", "s--", "^-", "v--", "D:", "x-"])}

    # error vs wall time, all methods
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for ax, (key, label) in zip(axes, METRICS):
        for m in methods:
            r = [x for x in rows if x["method"] == m]
            ax.loglog([x["wall_steps_s"] for x in r], [x[key] for x in r], style[m][0],
                      label=m, alpha=0.85)
            for x in r:
                tag = f"h={x['h']:g}" + (f",dt={x['dt']:g}" if x["dt"] and m.startswith("fem")
                                        and "fixed" in m else "")
                ax.annotate(tag, (x["wall_steps_s"], x[key]), fontsize=6, alpha=0.7)
        ax.set_xlabel("wall time of the time stepping (s)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "error_vs_wall.png", dpi=120)
    plt.close(fig)

    # error vs dt (fixed-step methods, one line per h) and vs h
    fixed = [m for m in methods if "fixed" in m]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, (key, label) in zip(axes[0], METRICS):
        colour = iter(plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4)
        for m in fixed:
            for h in sorted({x["h"] for x in rows if x["method"] == m}):
                c = next(colour)
                r = sorted((x for x in rows if x["method"] == m and x["h"] == h), key=lambda x: x["dt"])
                ax.loglog([x["dt"] for x in r], [x[key] for x in r], style[m], color=c,
                          label=f"{m} h={h:g}")
                r = [x for x in r if x["t" + key]]
                ax.loglog([x["dt"] for x in r], [x["t" + key] for x in r], style[m], color=c,
                          alpha=0.6, mfc="none", label=f"{m} h={h:g}: time error alone")
        ax.set_xlabel("dt")
        ax.set_ylabel(label)
        ax.set_title("filled: total error; open: vs the smallest dt at the same h", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    for ax, (key, label) in zip(axes[1], METRICS):
        for m in methods:
            r = finest_in_time(rows, m)
            ax.loglog([x["h"] for x in r], [x[key] for x in r], style[m], label=m)
        ax.set_xlabel("h")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[1][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "error_vs_dt_h.png", dpi=120)
    plt.close(fig)

    lines = ["| method | h | dt | steps | Newton its | linear its | wall (s) | L2 error | energy error | profile error |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['h']:g} | {fmt(r['dt'])} | {r['steps']} | {r['newton_its']} | "
                     f"{r['linear_its']} | {r['wall_steps_s']:.3g} | {r['err_l2']:.3g} | "
                     f"{r['err_energy']:.3g} | {r['err_profile']:.3g} |")
    table = "\n".join(lines)

    orders = ["| sweep | L2 | energy | profile |", "|---|---|---|---|"]
    for m in fixed:
        for h in sorted({x["h"] for x in rows if x["method"] == m}):
            r = [x for x in rows if x["method"] == m and x["h"] == h and x["terr_l2"]]
            if len(r) < 2:
                continue
            orders.append(f"| {m}, time error vs dt at h={h:g} (dt {min(x['dt'] for x in r):g}..{max(x['dt'] for x in r):g}, against the smallest dt) | "
                          + " | ".join(fmt(slope([x["dt"] for x in r], [x["t" + k] for x in r])) for k, _ in METRICS) + " |")
    for m in methods:
        r = finest_in_time(rows, m)
        hs = ", ".join(f"{x['h']:g}" for x in r)
        orders.append(f"| {m}, h sweep ({hs}) | "
                      + " | ".join(fmt(slope([x["h"] for x in r], [x[k] for x in r])) for k, _ in METRICS) + " |")
    order_table = "\n".join(orders)

    headline = equal_error(rows)
    (HERE / "headline.json").write_text(json.dumps(headline, indent=1))
    hl = ["| explicit point | metric | its error | its wall (s) | cheapest implicit with error <= it | wall (s) | ratio |",
          "|---|---|---|---|---|---|---|"]
    for x in headline:
        hl.append(f"| {x['explicit']} | {x['metric']} | {x['explicit_error']:.3g} | {x['explicit_wall_s']:.3g} | "
                  f"{x['implicit'] or 'none reaches it'} | {fmt(x['implicit_wall_s'])} | {fmt(x['ratio'])} |")
    (HERE / "report.md").write_text(
        "# Work-precision results (generated by report.py)\n\n## All points\n\n" + table
        + "\n\n## Observed orders (least-squares slopes of log error)\n\n" + order_table
        + "\n\n## Equal error: explicit vs the cheapest implicit point at least as accurate\n\n"
        + "\n".join(hl) + "\n")
    print(table + "\n\n" + order_table + "\n\n" + "\n".join(hl))


def finest_in_time(rows, m):
    """Per h: the point with the smallest dt (fixed-step methods) or the only one."""
    out = []
    for h in sorted({x["h"] for x in rows if x["method"] == m}):
        r = [x for x in rows if x["method"] == m and x["h"] == h]
        out.append(min(r, key=lambda x: x["dt"] if x["dt"] else math.inf) if "fixed" in m else r[0])
    return out


def equal_error(rows):
    out = []
    implicit = [r for r in rows if r["method"].startswith("fem")]
    for x in (r for r in rows if r["method"].startswith("fd")):
        for key, _ in METRICS:
            good = [r for r in implicit if r[key] <= x[key]]
            best = min(good, key=lambda r: r["wall_steps_s"]) if good else None
            out.append(dict(explicit=f"{x['method']} h={x['h']:g}", metric=key, explicit_error=x[key],
                            explicit_wall_s=x["wall_steps_s"],
                            implicit=(f"{best['method']} h={best['h']:g}"
                                      + (f" dt={best['dt']:g}" if best["dt"] else "")) if best else None,
                            implicit_error=best[key] if best else None,
                            implicit_wall_s=best["wall_steps_s"] if best else None,
                            ratio=x["wall_steps_s"] / best["wall_steps_s"] if best else None))
    return out


def fmt(v):
    if v is None or v == "":
        return "-"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


if __name__ == "__main__":
    main()
