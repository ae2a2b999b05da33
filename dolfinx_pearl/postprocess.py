"""`python -m dolfinx_pearl analyze RUN_DIR`: pearl analysis of a finished run from its files.

No dolfinx and no re-run: every stored phi, each on the mesh it was written on, comes out of
fields.xdmf/fields.h5 through runio (the one reader of run output; it follows each step's own
mesh reference, so a run continued on another number of ranks is read right).

Outputs (next to the JSON, default RUN_DIR/analysis.json), all replaced atomically:
analysis.json (final pearls, order of appearance, ratios, one entry per stored time),
analysis.csv (one row per stored time) and analysis.png (a strip of mirrored membrane shapes
over time, like the paper's Figs. 2b/3b/4b, above the pearl count vs time).
Under mpirun rank 0 does all the work; the other ranks wait for its answer.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import pathlib
import sys
import time

import numpy as np

from . import analysis, coordinates, runio
from .plots import plot_analysis
from .runio import write_json_atomic

CSV_COLUMNS = ["frame", "step", "t", "n_pearls", "min_neck", "connected", "n_gaps",
               "first_pearl_neck_ratio", "largest_pearl_radius", "smallest_pearl_radius",
               "z_tip", "tube_radius"]


class AnalysisError(RuntimeError):
    """Bad input to `analyze`: the CLI prints it as one line and exits 2."""


@contextlib.contextmanager
def _as_analysis_error():
    try:
        yield
    except runio.RunOutputError as e:  # StepNotReadable included: "still being written"
        raise AnalysisError(str(e)) from None


# --------------------------------------------------------------------------- reading
def open_run(run_dir, field: str = "phi"):
    """(RunOutput, its steps of ``field``) of a run folder (AnalysisError if bad)."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.exists():
        raise AnalysisError(f"run folder '{run_dir}' does not exist")
    if not run_dir.is_dir():
        raise AnalysisError(f"'{run_dir}' is not a folder")
    if not (run_dir / runio.H5_NAME).is_file():
        raise AnalysisError(f"'{run_dir}' is not a run folder (no {runio.H5_NAME})")
    with _as_analysis_error():
        output = runio.RunOutput(run_dir)
        return output, output.steps(field)


def _history_steps(run_dir, times):
    """history.csv's step number at each stored time ("" where none matches, or no history).
    The XDMF and the CSV print times differently, so they are matched to round-off."""
    try:
        with open(pathlib.Path(run_dir) / "history.csv", newline="") as f:
            rows = [(float(row["t"]), int(row["step"])) for row in csv.DictReader(f)]
    except (OSError, KeyError, ValueError, TypeError):
        rows = []
    out = []
    for t in times:
        near = [step for th, step in rows if abs(th - t) <= 1e-12 * max(abs(t), 1.0)]
        out.append(near[-1] if near else "")
    return out


# --------------------------------------------------------------------------- analysis
def analyse_run(run_dir, **find_pearls_kwargs):
    """Every stored phi analysed on its own mesh: (RunOutput, [Frame], [Profile], [PearlAnalysis])."""
    output, steps = open_run(run_dir)
    frames, profiles, snapshots = [], [], []
    with _as_analysis_error():
        for step in steps:
            frame = output.read(step)
            prof, pa = analysis.analyse(frame.points, frame.values, cells=frame.cells, t=frame.t,
                                        coords=coordinates.of_mesh(frame.points, frame.cells),
                                        **find_pearls_kwargs)
            frames.append(frame)
            profiles.append(prof)
            snapshots.append(pa)
    return output, frames, profiles, snapshots


def build_report(run_dir, output, frames, snapshots, settings):
    """analysis.json content and the analysis.csv rows."""
    steps_at = _history_steps(run_dir, [pa.t for pa in snapshots])
    order = analysis.pearl_order(snapshots)
    final = snapshots[-1]
    rows = []
    for k, pa in enumerate(snapshots):
        rows.append({
            "frame": k, "step": steps_at[k], "t": pa.t, "n_pearls": pa.n_pearls,
            "min_neck": pa.min_neck_radius, "connected": pa.connected, "n_gaps": len(pa.gaps),
            "first_pearl_neck_ratio": pa.first_pearl_neck_ratio,
            "largest_pearl_radius": pa.largest_pearl_radius,
            "smallest_pearl_radius": pa.smallest_pearl_radius,
            "z_tip": pa.z_tip, "tube_radius": pa.tube_radius})
    with_pearls = [pa.t for pa in snapshots if pa.n_pearls > 0]
    pinched = [pa.t for pa in snapshots if pa.gaps]
    report = {
        "run_dir": str(run_dir),
        "source": runio.H5_NAME,
        "settings": settings,
        "n_vertices": int(len(frames[-1].points)), "n_cells": int(len(frames[-1].cells)),
        "stored_times": len(frames), "t_first": frames[0].t, "t_last": frames[-1].t,
        "fields": output.fields,
        # the state at the last stored time
        "t": final.t,
        "n_pearls": final.n_pearls,
        "pearls": [{"z": z, "r": r} for z, r in final.pearls],
        "necks": [{"z": z, "r": r} for z, r in final.necks],
        "min_neck": final.min_neck_radius,
        "connected": final.connected,
        "gaps": final.gaps,
        "first_pearl_neck_ratio": final.first_pearl_neck_ratio,
        "first_neck_pinched": final.first_pearl_neck_ratio == math.inf,
        "largest_pearl_radius": final.largest_pearl_radius,
        "smallest_pearl_radius": final.smallest_pearl_radius,
        "z_tip": final.z_tip,
        # over the run
        "max_pearls": max(pa.n_pearls for pa in snapshots),
        "t_first_pearl": with_pearls[0] if with_pearls else None,
        "t_first_pinch": pinched[0] if pinched else None,
        "pearl_order": [{"t": t, "z": z, "distance_from_tip": d} for t, z, d in order.appeared],
        "tip_first": order.tip_first,
        "steps": [pa.to_dict() for pa in snapshots],
    }
    return analysis.to_dict(report), rows


def write_csv_atomic(path, rows, columns):
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow([_csv_value(row.get(c, "")) for c in columns])
    os.replace(tmp, path)


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)     # inf stays 'inf': a pinched first neck
    return v


# --------------------------------------------------------------------------- figure
# --------------------------------------------------------------------------- command
def analyze(run_dir, out=None, **find_pearls_kwargs):
    """Analyse a run folder and write analysis.json/.csv/.png (serial).  Returns the report."""
    wall0 = time.perf_counter()
    run_dir = pathlib.Path(run_dir)
    output, frames, profiles, snapshots = analyse_run(run_dir, **find_pearls_kwargs)
    out = pathlib.Path(out) if out else run_dir / "analysis.json"
    if out.is_dir():
        raise AnalysisError(f"--out '{out}' is a folder; give a file name like {out / 'analysis.json'}")
    if not out.parent.is_dir():
        raise AnalysisError(f"cannot write '{out}': folder '{out.parent}' does not exist")
    if not os.access(out.parent, os.W_OK):
        raise AnalysisError(f"cannot write '{out}': no permission")
    settings = dict(min_prominence=0.05, relative=True, tube_radius=None, pinch_radius=0.0)
    settings.update(find_pearls_kwargs)
    report, rows = build_report(run_dir, output, frames, snapshots, settings)
    title = _scene_name(run_dir)
    try:
        plot_analysis(out.with_suffix(".png"), frames, profiles, snapshots, title)
        write_csv_atomic(out.with_suffix(".csv"), rows, CSV_COLUMNS)
        report["wall_s"] = time.perf_counter() - wall0
        report["outputs"] = [out.name, out.with_suffix(".csv").name, out.with_suffix(".png").name]
        write_json_atomic(out, report)
    except OSError as e:
        raise AnalysisError(f"cannot write next to '{out}': {runio.first_line(e)}") from None
    return report


def _scene_name(run_dir):
    try:
        return json.loads((pathlib.Path(run_dir) / "summary.json").read_text())["scene"]
    except (OSError, ValueError, KeyError, TypeError):
        return pathlib.Path(run_dir).name


def analyze_collective(comm, run_dir, out=None, **kwargs):
    """``analyze`` on rank 0 while the other ranks wait (without spinning a core); every rank
    returns rank 0's report or raises its AnalysisError."""
    if comm.size == 1:
        return analyze(run_dir, out, **kwargs)
    answer = None
    if comm.rank == 0:
        try:
            answer = ("ok", analyze(run_dir, out, **kwargs))
        except AnalysisError as e:
            answer = ("error", str(e))
        except BaseException:
            _release(comm, ("crash", "rank 0 failed, see its traceback"))
            raise
        _release(comm, answer)
    else:
        answer = _wait(comm)
    kind, value = answer
    if kind != "ok":
        raise AnalysisError(value)
    return value


def _release(comm, answer):
    comm.Ibarrier().Wait()
    comm.bcast(answer, root=0)


def _wait(comm):
    req = comm.Ibarrier()
    while not req.Test():     # a blocking bcast would spin at 100 % CPU next to rank 0
        time.sleep(0.02)
    return comm.bcast(None, root=0)


def print_report(report, stream=None):
    """A few human lines about the final state."""
    stream = stream or sys.stdout
    ratio = report["first_pearl_neck_ratio"]
    ratio_s = "pinched" if report["first_neck_pinched"] else (f"{ratio:.3g}" if ratio else "-")
    pearls = ", ".join(f"(z={p['z']:.3g}, r={p['r']:.3g})" for p in report["pearls"]) or "none"
    print(f"analyzed {report['stored_times']} stored times (t = {report['t_first']:.4g} .. "
          f"{report['t_last']:.4g}) of {report['run_dir']} in {report['wall_s']:.2f} s", file=stream)
    print(f"final: {report['n_pearls']} pearl(s) {pearls}; smallest neck "
          f"{report['min_neck'] if report['min_neck'] is None else format(report['min_neck'], '.3g')}; "
          f"first pearl/neck {ratio_s}; {'connected' if report['connected'] else 'pinched off'}",
          file=stream)
    print(f"pearls appeared {'tip first' if report['tip_first'] else 'not tip first'} "
          f"({len(report['pearl_order'])} seen); wrote {', '.join(report['outputs'])}", file=stream)
