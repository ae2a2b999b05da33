"""Open a dolfinx_pearl run in ParaView's own XDMF reader, check it, and render the pearls.

    pvpython render_pearls.py RUN_DIR OUT.png [--time T] [--size W H] [--json REPORT.json]
    xvfb-run -a pvpython render_pearls.py RUN_DIR OUT.png     # on a machine without a display

Debian's ParaView renders through X (its offscreen mode needs a display too), hence xvfb-run
on a headless machine.  Runs with ParaView 5.11 (Debian 12); plain ParaView Python, nothing
from dolfinx_pearl is imported.

What it does:
  1. reads RUN_DIR/fields.xdmf with Xdmf3ReaderS (it reads dolfinx 0.5's XDMF as one
     unstructured grid per time; the older XDMFReader returns the bare mesh grid as an extra
     block next to the field, doubling points and cells);
  2. checks the reader's time steps against history.csv (every row whose step is a multiple of
     output.every, plus the last row: what the run writes) and its point arrays against
     summary.json's output.fields;
  3. renders phi at the last stored time (or --time) reflected about the axis r = 0, with the
     membrane phi = 0 as a black line, to OUT.png; a 3D run (geometry.coordinates = "3d"):
     the membrane phi = 0 as a surface, coloured by its distance from the axis, the quarter
     domain mirrored into the whole tube, seen from the side.
It prints a JSON report (times, arrays, checks, bounds) as its last line of output, and
exits 0 when every check passes, 1 when one fails (the picture is still written), 2 on bad
input.
"""
import argparse
import csv
import json
import os
import sys


def fail(message, code=2):
    script = os.path.splitext(os.path.basename(sys.argv[0]))[0]   # render_pearls, render_flow
    print(f"{script}: error: {message}", file=sys.stderr, flush=True)
    sys.exit(code)


def expected_times(run_dir):
    """Times the run wrote to fields.xdmf, from history.csv and summary.json."""
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    out = summary["parameters"]["output"]
    with open(os.path.join(run_dir, "history.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    every = int(out.get("every", 1))
    times = [float(r["t"]) for r in rows if int(r["step"]) % every == 0]
    if rows and int(rows[-1]["step"]) % every != 0:
        times.append(float(rows[-1]["t"]))
    return times, list(out["fields"]), summary


def same_times(a, b, rtol=1e-9):
    return len(a) == len(b) and all(abs(x - y) <= rtol * max(abs(x), abs(y), 1.0)
                                    for x, y in zip(a, b))


def main(argv):
    ap = argparse.ArgumentParser(prog="render_pearls.py", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("png")
    ap.add_argument("--time", type=float, default=None, help="time to render (default: last)")
    ap.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"),
                    help="image size in pixels (default: 1200 wide, height from the domain)")
    ap.add_argument("--json", default=None, help="also write the report to this file")
    args = ap.parse_args(argv)

    check_outputs(args.png, args.json)
    stored = run_files(args.run_dir)
    pvs, reader, report = open_reader(stored, args.time)
    geometry = stored[3].get("parameters", {}).get("geometry", {})
    report["coordinates"] = geometry.get("coordinates", "axisymmetric")
    t_show = report["t_rendered"]
    if report["checks"]["has_phi"] and report["coordinates"] == "3d":
        report.update(render_3d(pvs, reader, t_show, args.png, args.size,
                                geometry.get("symmetry", "quarter")))
    elif report["checks"]["has_phi"]:
        report.update(render(pvs, reader, t_show, args.png, args.size))
    return finish(report, args.json)


def check_outputs(*paths):
    """Bad input before anything is read or written: an output whose folder does not exist or
    cannot be written (ParaView would only log its failure to write the picture)."""
    for path in paths:
        if path is None:
            continue
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            fail(f"cannot write '{path}': no such folder or not writable")


def run_files(run_dir):
    """(fields.xdmf's path, the times history.csv and summary.json say it holds, the fields
    summary.json names, summary.json); bad input (no run folder, unreadable files): exit 2."""
    xdmf = os.path.join(run_dir, "fields.xdmf")
    if not os.path.isfile(xdmf):
        fail(f"'{run_dir}' is not a run folder (no fields.xdmf)")
    try:
        return (xdmf, *expected_times(run_dir))
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"cannot read the run's history.csv/summary.json: {e}")


def open_reader(stored, t_wanted):
    """ParaView's Xdmf3ReaderS on the run's fields.xdmf, updated at the stored time nearest
    t_wanted (default: the last): (paraview.simple, the reader, the report with its checks)."""
    xdmf, times_expected, fields_expected, summary = stored
    from paraview import simple as pvs
    from paraview import servermanager as sm

    reader = pvs.Xdmf3ReaderS(FileName=[os.path.abspath(xdmf)])
    steps = reader.TimestepValues          # a bare float when there is one time step
    times = ([] if steps is None else [float(t) for t in steps] if hasattr(steps, "__len__")
             else [float(steps)])
    if not times:
        fail(f"ParaView's reader found no time steps in {xdmf}")
    t_show = times[-1] if t_wanted is None else min(times, key=lambda t: abs(t - t_wanted))
    reader.UpdatePipeline(t_show)
    sizes = piece_sizes(reader)
    n_points, n_cells = sizes[0] if sizes else (0, 0)
    arrays = sorted(reader.PointData.keys())
    phi_range = list(reader.PointData["phi"].GetRange()) if "phi" in arrays else None

    checks = {
        "times_match_history": same_times(times, times_expected),
        "arrays_match_summary": arrays == sorted(fields_expected),
        "has_phi": "phi" in arrays,
        "has_cells": n_cells > 0,
        "pieces_on_one_mesh": len(set(sizes)) == 1,
    }
    report = {
        "reader": "Xdmf3ReaderS", "paraview": paraview_version(pvs, sm),
        "run_dir": os.path.dirname(xdmf), "status": summary.get("status"),
        "n_times": len(times), "n_times_expected": len(times_expected),
        "t_first": times[0], "t_last": times[-1], "t_rendered": t_show,
        "arrays": arrays, "arrays_expected": sorted(fields_expected),
        "n_points": n_points, "n_cells": n_cells, "n_pieces": len(sizes),
        "phi_range": phi_range, "checks": checks,
    }
    return pvs, reader, report


def piece_sizes(reader):
    """(vertices, cells) of each piece of the reader's output.  dolfinx stores each field as
    its own grid collection on the one mesh, which Xdmf3ReaderS returns as one piece per field:
    the reader's data information sums over them (phi and mu: twice the mesh's vertices)."""
    data = reader.GetClientSideObject().GetOutputDataObject(0)   # pvpython's built-in server
    if not data.IsA("vtkCompositeDataSet"):
        return [(data.GetNumberOfPoints(), data.GetNumberOfCells())]
    sizes, it = [], data.NewIterator()
    it.InitTraversal()
    while not it.IsDoneWithTraversal():
        piece = it.GetCurrentDataObject()
        sizes.append((piece.GetNumberOfPoints(), piece.GetNumberOfCells()))
        it.GoToNextItem()
    return sizes


def finish(report, json_path):
    """Print the report as the last line (and to json_path); exit 1 if a check failed."""
    print(json.dumps(report))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(report, f, indent=2)
    failed = [k for k, ok in report["checks"].items() if not ok]
    if failed:
        fail(f"check(s) failed: {', '.join(failed)} (see the report above)", code=1)
    return 0


def paraview_version(pvs, sm):
    try:
        return sm.vtkSMProxyManager.GetParaViewSourceVersion()   # "paraview version 5.11.0"
    except AttributeError:
        return str(pvs.GetParaViewVersion())


def white_view(pvs, size, t):
    """A render view of SIZE pixels at time t: white, no orientation axes."""
    view = pvs.CreateRenderView()
    view.ViewSize = list(size)
    view.ViewTime = t
    view.Background = [1.0, 1.0, 1.0]
    view.OrientationAxesVisibility = 0
    if hasattr(view, "UseColorPaletteForBackground"):
        view.UseColorPaletteForBackground = 0
    return view


def render(pvs, reader, t, png, size):
    """phi reflected about r = 0 with the phi = 0 contour; returns bounds and contour size."""
    full = pvs.Reflect(Input=reader, Plane="Y", Center=0.0, CopyInput=1)   # r -> -r, keep r
    membrane = pvs.Contour(Input=full, ContourBy=["POINTS", "phi"], Isosurfaces=[0.0])
    full.UpdatePipeline(t)
    membrane.UpdatePipeline(t)
    bounds = list(full.GetDataInformation().GetBounds())[:4]
    size = size or plane_size(bounds)
    view = white_view(pvs, size, t)

    shown = pvs.Show(full, view)
    pvs.ColorBy(shown, ("POINTS", "phi"))
    lut = pvs.GetColorTransferFunction("phi")
    lut.ApplyPreset("Cool to Warm", True)
    lut.RescaleTransferFunction(-1.0, 1.0)
    show_line(pvs, membrane, view)
    caption(pvs, view, f"phi at t = {t:.4g}: blue -1 inside, red +1 outside, membrane phi = 0 "
                       f"black; mirrored about the axis r = 0")
    fit_plane(pvs, view, bounds, size)
    save(pvs, view, png, size)
    return {"png": png, "image_size": list(size), "bounds_reflected": bounds,
            "contour_points": membrane.GetDataInformation().GetNumberOfPoints()}


MARGIN = 40   # pixels above and below a plane picture's domain, for the caption


def plane_size(bounds, width=1200, margin=MARGIN):
    """A plane picture's pixels: WIDTH wide, as high as the domain (x0, x1, y0, y1) needs."""
    x0, x1, y0, y1 = bounds[:4]
    return [width, int(min(max(width * (y1 - y0) / max(x1 - x0, 1e-12), 100), 1100)) + 2 * margin]


def show_line(pvs, source, view, width=2.5, color=(0.0, 0.0, 0.0)):
    """SOURCE (a contour) drawn as a plain line, black by default."""
    line = pvs.Show(source, view)
    pvs.ColorBy(line, None)
    line.AmbientColor = line.DiffuseColor = list(color)
    line.LineWidth = width
    return line


def caption(pvs, view, words, font_size=14):
    """WORDS in black in the view's upper left corner."""
    text = pvs.Show(pvs.Text(Text=words), view)
    text.WindowLocation = "Upper Left Corner"
    text.FontSize = font_size
    text.Color = [0.0, 0.0, 0.0]


def fit_plane(pvs, view, bounds, size, margin=MARGIN):
    """Look at the plane z = 0 from above, the domain (x0, x1, y0, y1) filling the view
    between the margins (half the visible height is the parallel scale)."""
    x0, x1, y0, y1 = bounds[:4]
    view.InteractionMode = "2D"
    view.CameraPosition = [0.0, 0.0, 1.0]
    view.CameraViewUp = [0.0, 1.0, 0.0]
    view.CameraParallelProjection = 1
    pvs.ResetCamera(view)
    w, h = size[0], size[1] - 2 * margin
    view.CameraParallelScale = 0.51 * max(y1 - y0, (x1 - x0) * h / w) * size[1] / h


def save(pvs, view, png, size):
    pvs.Render(view)
    pvs.SaveScreenshot(png, view, ImageResolution=list(size), TransparentBackground=0)
    pvs.Delete(view)      # before exit: a live view makes pvpython's exit raise an X error
    del view


def render_3d(pvs, reader, t, png, size, symmetry):
    """The phi = 0 surface of a 3D run (axis z), mirrored into the whole tube when the run
    holds a quarter (the planes x = 0 and y = 0 are mirrors), coloured by r = sqrt(x^2 + y^2)."""
    whole = reader
    if symmetry == "quarter":   # mirror the field, then contour: the normals (from grad phi) agree
        whole = pvs.Reflect(Input=pvs.Reflect(Input=reader, Plane="X", Center=0.0, CopyInput=1),
                            Plane="Y", Center=0.0, CopyInput=1)
    whole = pvs.Contour(Input=whole, ContourBy=["POINTS", "phi"], Isosurfaces=[0.0],
                        ComputeNormals=1)
    radius = pvs.Calculator(Input=whole, ResultArrayName="r", Function="sqrt(coordsX^2+coordsY^2)")
    radius.UpdatePipeline(t)
    x0, x1, y0, y1, z0, z1 = list(radius.GetDataInformation().GetBounds())
    n_points = radius.GetDataInformation().GetNumberOfPoints()
    if size is None:
        size = [1400, int(min(max(1400 * (y1 - y0) / max(z1 - z0, 1e-12), 200), 1000)) + 160]
    view = white_view(pvs, size, t)
    shown = pvs.Show(radius, view)
    for name, value in (("UseLight", 0), ("LightSwitch", 1)):   # a headlight, no light kit
        if hasattr(view, name):
            setattr(view, name, value)
    pvs.ColorBy(shown, ("POINTS", "r"))
    lut = pvs.GetColorTransferFunction("r")
    lut.ApplyPreset("Viridis (matplotlib)", True)
    r_range = radius.PointData["r"].GetRange() if n_points else (0.0, 1.0)
    lut.RescaleTransferFunction(0.0, max(r_range[1], 1e-12))
    bar = pvs.GetScalarBar(lut, view)
    bar.Title, bar.ComponentTitle = "distance from the axis", ""
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    bar.Orientation, bar.WindowLocation = "Horizontal", "Upper Right Corner"   # clear of the tube
    shown.SetScalarBarVisibility(view, True)
    caption(pvs, view, f"membrane phi = 0 at t = {t:.4g}"
                       + (" (the quarter domain mirrored)" if symmetry == "quarter" else ""))
    # from the side, a little above: the tube's axis z runs left to right
    zc, span = 0.5 * (z0 + z1), max(z1 - z0, y1 - y0, 1e-12)
    view.CameraFocalPoint = [0.0, 0.0, zc]
    view.CameraPosition = [0.0, -2.0 * span, zc]
    view.CameraViewUp = [-1.0, 0.0, 0.0]   # x up on the screen, so z (the axis) runs across
    view.CameraParallelProjection = 1
    view.GetActiveCamera().Elevation(20.0)   # a little from above: the surface reads as 3D
    pvs.ResetCamera(view)
    view.CameraParallelScale = 0.55 * max(y1 - y0, (z1 - z0) * size[1] / size[0])
    save(pvs, view, png, size)
    return {"png": png, "image_size": list(size), "bounds_surface": [x0, x1, y0, y1, z0, z1],
            "contour_points": n_points, "symmetry": symmetry}


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
