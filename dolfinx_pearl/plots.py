"""The pictures of a run (shape.png, energy.png, strip.png, pearls.png, analysis.png): matplotlib
and numpy only, so the readers of run output need no dolfinx."""
import os
import pathlib

import matplotlib

matplotlib.use("Agg")  # files only, never a display
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def plot_shape(path, points, phi, title, profile=None):
    """The phi = 0 contour in the (z, r) plane, mirrored about the axis (a 3D field: its
    ``profile``, the analysis.Profile averaged over azimuth)."""
    if profile is not None:
        plot_strip(path, [(None, profile.segments)], title)
        return
    z, r = points[:, 0], points[:, 1]
    tri = mtri.Triangulation(np.concatenate([z, z]), np.concatenate([r, -r]))
    fig, ax = plt.subplots(figsize=(10, 10 * (np.ptp(r) * 2) / max(np.ptp(z), 1e-12) + 1.0))
    ax.tricontourf(tri, np.concatenate([phi, phi]), levels=[-1e9, 0.0], colors=["#9ecae1"])
    ax.tricontour(tri, np.concatenate([phi, phi]), levels=[0.0], colors="k", linewidths=1.0)
    ax.axhline(0.0, color="0.6", lw=0.5, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("z")
    ax.set_ylabel("r (mirrored)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_energy(path, rows, title):
    t = np.array([r["t"] for r in rows])
    e = np.array([r["energy_helfrich"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(t) > 2 and t[1] > 0:
        ax.semilogx(t[1:], e[1:], "-o", ms=2)
        ax.set_xlabel("t (log)")
    else:
        ax.plot(t, e, "-o", ms=2)
        ax.set_xlabel("t")
    ax.set_ylabel("Helfrich energy (kappa = 1)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_strip(path, snapshots, title, r_max=None):
    """Snapshots of the membrane contour over time, mirrored about the axis, one row each
    (the paper's Figs. 2b, 3b, 4b); with no snapshot, one empty row that says so."""
    if not snapshots:
        fig, ax = plt.subplots(figsize=(10, 1.5))
        ax.text(0.5, 0.5, "no membrane state recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        ax.set_title(title)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    segs = [np.asarray(s, dtype=float).reshape(-1, 2, 2) for _, s in snapshots]
    allpts = np.concatenate([s.reshape(-1, 2) for s in segs if s.size] or [np.zeros((1, 2))])
    z0, z1 = allpts[:, 0].min(), allpts[:, 0].max()
    rm = r_max or max(allpts[:, 1].max(), 1e-12)
    aspect = 2 * rm / max(z1 - z0, 1e-12)
    step = matplotlib.ticker.MaxNLocator(2, steps=[1, 2, 5, 10]).tick_values(0, rm)[1]
    radius_ticks = [-step, 0.0, step]
    radius_labels = matplotlib.ticker.FuncFormatter(lambda v, _: f"{abs(v):g}")
    fig, axes = plt.subplots(len(snapshots), 1, squeeze=False,
                             figsize=(10, max(1.5, len(snapshots) * (10 * aspect + 0.35))))
    for ax, (t, _), s in zip(axes[:, 0], snapshots, segs):
        mirrored = s.copy()
        mirrored[:, :, 1] *= -1
        ax.add_collection(LineCollection(np.concatenate([s, mirrored]), colors="k", linewidths=0.8))
        ax.set_xlim(z0 - 1, z1 + 1)
        ax.set_ylim(-rm * 1.05, rm * 1.05)
        ax.set_aspect("equal")
        ax.set_yticks(radius_ticks)
        ax.yaxis.set_major_formatter(radius_labels)  # mirrored: |r| on both sides
        ax.tick_params(axis="y", labelsize=7)
        ax.set_ylabel("r", fontsize=8)
        if t is not None:
            ax.text(0.005, 0.5, f"t = {t:.3g}", transform=ax.transAxes, fontsize=8, va="center")
    axes[-1, 0].set_xlabel("z")
    axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_pearls(path, rows, title):
    """Number of pearls and the smallest neck radius against time."""
    t = np.array([float(r["t"]) for r in rows])
    n = np.array([float(r.get("n_pearls", 0) or 0) for r in rows])
    neck = np.array([float(r["min_neck"]) if r.get("min_neck", "") != "" else np.nan for r in rows])
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    a1.step(t, n, where="post")
    a1.set_ylabel("pearls")
    a2.plot(t, neck, "-o", ms=2)
    a2.set_ylabel("smallest neck radius")
    a2.set_xlabel("t")
    a1.set_title(title)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def snapshot_frames(snapshots, max_frames=7):
    """Frames for the strip: first, each first appearance of a new pearl count, last;
    padded with evenly spaced frames (or thinned evenly) to at most max_frames."""
    n = len(snapshots)
    picks = {0, n - 1}
    best = 0
    for k, pa in enumerate(snapshots):
        if pa.n_pearls > best:
            best = pa.n_pearls
            picks.add(k)
    picks = sorted(picks)
    if len(picks) > max_frames:
        keep = np.linspace(0, len(picks) - 1, max_frames).round().astype(int)
        picks = [picks[i] for i in keep]
    for k in np.linspace(0, n - 1, min(n, max_frames)).round().astype(int).tolist():
        if len(picks) >= min(n, max_frames):
            break
        if k not in picks:
            picks.append(k)
    return sorted(set(picks))


def _mirrored(frame):
    """The frame's triangulation and values reflected about the axis (r -> -r)."""
    z, r, n = frame.points[:, 0], frame.points[:, 1], len(frame.points)
    tri = mtri.Triangulation(np.concatenate([z, z]), np.concatenate([r, -r]),
                             np.concatenate([frame.cells, frame.cells + n]))
    return tri, np.concatenate([frame.values, frame.values])


def _draw_membrane(ax, frame, profile):
    """phi < 0 filled on the frame's own triangles, mirrored; a 3D frame (tetrahedra): its
    azimuthally averaged profile r(z), mirrored."""
    if frame.cells.shape[1] == 4:
        ax.add_collection(LineCollection(profile.mirrored_segments(), colors="k", linewidths=0.8))
        return
    mirrored, both = _mirrored(frame)
    ax.tricontourf(mirrored, both, levels=[-1e9, 0.0], colors=["#9ecae1"])
    ax.tricontour(mirrored, both, levels=[0.0], colors="k", linewidths=0.8)


def plot_analysis(path, stored, profiles, snapshots, title):
    """Strip of mirrored shapes (phi < 0 filled, pearls marked) over time + pearl count vs t;
    each shape drawn on the mesh its frame was stored on (``stored``: the runio Frames; 3D
    frames: the averaged profile)."""
    frames = snapshot_frames(snapshots)
    if stored[-1].cells.shape[1] == 4:  # the (z, r) extent of the 3D domain: the profile's
        z, r = profiles[-1].z, np.array([0.0, float(np.hypot(*stored[-1].points[:, :2].T).max())])
    else:
        z, r = stored[-1].points[:, 0], stored[-1].points[:, 1]
    # crop to the membrane: the far field of the domain is empty
    seg = np.concatenate([profiles[k].segments.reshape(-1, 2) for k in frames])
    if len(seg):
        z_hi = min(z.max(), seg[:, 0].max() + 0.1 * np.ptp(z))
        r_hi = min(r.max(), 1.15 * seg[:, 1].max())
    else:
        z_hi, r_hi = z.max(), r.max()
    z_lo = z.min()
    width, axes_frac = 9.0, 0.82
    row_h = float(np.clip(width * axes_frac * 2 * r_hi / max(z_hi - z_lo, 1e-12), 0.4, 3.0)) + 0.15
    fig = plt.figure(figsize=(width, row_h * len(frames) + 3.5))
    grid = fig.add_gridspec(len(frames) + 2, 1, height_ratios=[row_h] * len(frames) + [0.5, 2.6],
                            left=0.14, right=0.9, top=0.97, bottom=0.06, hspace=0.12)
    for row, k in enumerate(frames):
        ax = fig.add_subplot(grid[row])
        pa = snapshots[k]
        _draw_membrane(ax, stored[k], profiles[k])
        if pa.pearls:
            pz, pr = np.array(pa.pearls).T
            ax.plot(pz, pr, "v", color="#d62728", ms=4)
        if pa.necks:
            nz, nr = np.array(pa.necks).T
            ax.plot(nz, nr, "^", color="#2ca02c", ms=4)
        ax.set_xlim(z_lo, z_hi)
        ax.set_ylim(-r_hi, r_hi)
        ax.set_aspect("equal")
        ax.set_yticks([])
        ax.tick_params(labelbottom=row == len(frames) - 1)
        ax.set_ylabel(f"t={pa.t:.3g}\n{pa.n_pearls} pearl{'s' if pa.n_pearls != 1 else ''}",
                      rotation=0, ha="right", va="center", fontsize=8)
        if row == 0:
            ax.set_title(f"{title}: membrane (phi < 0 filled), pearls v, necks ^")
    ax.set_xlabel("z", labelpad=1)
    ax = fig.add_subplot(grid[-1])
    t = np.array([pa.t for pa in snapshots])
    count = np.array([pa.n_pearls for pa in snapshots])
    neck = np.array([np.nan if pa.min_neck_radius is None else pa.min_neck_radius
                     for pa in snapshots])
    log_t = len(t) > 2 and t[-1] > 0 and (t > 0).sum() >= 2
    sel = t > 0 if log_t else np.ones_like(t, dtype=bool)
    ax.step(t[sel], count[sel], where="post", color="#d62728", label="pearls")
    ax.set_ylabel("number of pearls", color="#d62728")
    ax.set_xlabel("t (log)" if log_t else "t")
    if log_t:
        ax.set_xscale("log")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    if np.isfinite(neck).any():
        ax2 = ax.twinx()
        ax2.plot(t[sel], neck[sel], "o-", ms=2, color="#2ca02c")
        ax2.set_ylabel("smallest neck radius", color="#2ca02c")
        ax2.set_ylim(bottom=0)
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    os.replace(tmp, path)
