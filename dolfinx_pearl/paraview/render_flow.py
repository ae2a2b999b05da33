"""Render one stored time of a flow run (model.flow = "stokes"): the membrane and streamlines.

    pvpython render_flow.py RUN_DIR OUT.png [--time T] [--seeds N] [--size W H] [--json R.json]
    xvfb-run -a pvpython render_flow.py RUN_DIR OUT.png       # on a machine without a display

The run must have written its velocity (output.fields with "velocity": the P2 velocity
interpolated to a P1 vector).  ParaView's own XDMF reader opens fields.xdmf and the run is
checked as render_pearls.py checks it (its sibling here: the reader, the checks against
history.csv and summary.json, the view and the JSON report are that script's).  Then, at the
last stored time (or --time T, which must be a stored time):

  * streamlines of u = (u_z, u_r), ParaView's StreamTracer from a grid of seeds over the
    meridional half-plane (--seeds N along its longer side), traced both ways; in the plane
    (z, r) they are the level lines of the Stokes stream function (r u = curl psi), so the
    planar tracer draws the axisymmetric flow's true streamlines;
  * the streamlines and the field mirrored about the axis r = 0 (the whole tube's meridional
    plane), the lines coloured by |u| on a log scale with a colour bar in the run's units
    (kappa = 1: velocity in kappa/(eta l^2), time in eta l^3/kappa, l the scene's length unit);
  * the membrane phi = 0 as a black line over the pale inside (phi < 0).

The JSON report (last line of output) adds the streamlines' point and line counts and their
extent (half-plane and mirrored), the seeds and |u|'s range.  Exit 0, 1 if a check fails (no
streamline, say, when u = 0; the picture is still written), 2 on bad input (not a run folder,
not a flow run: no velocity stored, no such stored time).  The flow model is 2D (axisymmetric
or cartesian2d), so there is no 3D flow run to render.
"""
import argparse
import math
import sys

import render_pearls as rp   # this script's sibling (pvpython puts the script's folder first)


def main(argv):
    ap = argparse.ArgumentParser(prog="render_flow.py", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("png")
    ap.add_argument("--time", type=float, default=None, help="stored time to render (default: last)")
    ap.add_argument("--seeds", type=int, default=16, help="seeds along the domain's longer side")
    ap.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"),
                    help="image size in pixels (default: 1200 wide, height from the domain)")
    ap.add_argument("--json", default=None, help="also write the report to this file")
    args = ap.parse_args(argv)
    if args.seeds < 2:
        rp.fail(f"--seeds must be at least 2, not {args.seeds}")

    rp.check_outputs(args.png, args.json)
    stored = rp.run_files(args.run_dir)
    _, times, fields, summary = stored
    params = summary.get("parameters", {})
    if "velocity" not in fields:
        rp.fail(f"'{args.run_dir}' is not a flow run with its velocity stored (model.flow = "
                f"{params.get('model', {}).get('flow', 'none')!r}, output.fields = {fields})")
    t_show = stored_time(times, args.time)
    pvs, reader, report = rp.open_reader(stored, t_show)
    joined = joined_fields(pvs, reader) if report["checks"]["has_phi"] else None
    if joined is not None:
        joined.UpdatePipeline(report["t_rendered"])
    report["checks"]["velocity_on_phi_mesh"] = (
        joined is not None and "velocity" in joined.PointData.keys())
    if report["checks"]["velocity_on_phi_mesh"]:
        report.update(render(pvs, joined, report["t_rendered"], args, params))
        report["checks"]["has_streamlines"] = report["streamline_points"] > 0
    return rp.finish(report, args.json)


def stored_time(times, t_wanted):
    """The stored time T names (default: the last); none within 1e-6 relative: exit 2."""
    if not times:
        rp.fail("the run's history.csv has no rows: nothing is stored")
    if t_wanted is None:
        return times[-1]
    nearest = min(times, key=lambda t: abs(t - t_wanted))
    if not math.isfinite(t_wanted) or abs(nearest - t_wanted) > 1e-6 * max(abs(t_wanted), times[-1], 1.0):
        rp.fail(f"no stored time t = {t_wanted:g} ({len(times)} stored, from {times[0]:.10g} to "
                f"{times[-1]:.10g}; the nearest is {nearest:.10g})")
    return nearest


def units(params):
    """The run's velocity and time units (kappa = 1; lengths in the scene's unit l), in ASCII:
    ParaView's fonts draw Greek letters in some runs and not in others."""
    eta = float(params.get("model", {}).get("viscosity", 1.0))
    if eta == 1.0:
        return "kappa/(eta l^2)", "eta l^3/kappa", ""
    return "kappa/(eta0 l^2)", "eta0 l^3/kappa", f", eta = {eta:g} eta0"


def seed_plane(pvs, bounds, n_long):
    """A grid of seed points over the domain (x0, x1, y0, y1), N_LONG along its longer side,
    half a spacing in from the walls."""
    x0, x1, y0, y1 = bounds[:4]
    spacing = max(x1 - x0, y1 - y0) / n_long
    nx, ny = (max(2, round((b - a) / spacing)) for a, b in ((x0, x1), (y0, y1)))
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    plane = pvs.Plane(Origin=[x0 + dx / 2, y0 + dy / 2, 0.0], Point1=[x1 - dx / 2, y0 + dy / 2, 0.0],
                      Point2=[x0 + dx / 2, y1 - dy / 2, 0.0], XResolution=nx - 1, YResolution=ny - 1)
    return plane, nx * ny


# dolfinx's XDMF stores each field as its own grid collection on the one mesh, which
# Xdmf3ReaderS returns as pieces, one field each: put phi and the velocity on one grid (the
# pieces' points compared, not assumed, to be the same).
JOIN_FIELDS = """
import numpy as np
from vtkmodules.util.numpy_support import vtk_to_numpy
data = self.GetInputDataObject(0, 0)
pieces, it = [], data.NewIterator()
it.InitTraversal()
while not it.IsDoneWithTraversal():
    pieces.append(it.GetCurrentDataObject())
    it.GoToNextItem()
base = [p for p in pieces if p.GetPointData().HasArray("phi")][0]
out = self.GetUnstructuredGridOutput()
out.ShallowCopy(base)
points = vtk_to_numpy(base.GetPoints().GetData())
for p in pieces:
    same = p.GetNumberOfPoints() == len(points) and np.array_equal(
        vtk_to_numpy(p.GetPoints().GetData()), points)
    if same and p.GetPointData().HasArray("velocity"):
        out.GetPointData().AddArray(p.GetPointData().GetArray("velocity"))
"""


def joined_fields(pvs, reader):
    return pvs.ProgrammableFilter(Input=reader, Script=JOIN_FIELDS,
                                  OutputDataSetType="vtkUnstructuredGrid")


def streamlines(pvs, fields, bounds, n_long):
    """Streamlines of the planar u in the half-plane, traced both ways from a grid of seeds."""
    u = pvs.Calculator(Input=fields, ResultArrayName="u",   # a 3-vector in the plane z = 0
                       Function="velocity_X*iHat+velocity_Y*jHat")
    seeds, n_seeds = seed_plane(pvs, bounds, n_long)
    span = (bounds[1] - bounds[0]) + (bounds[3] - bounds[2])
    lines = pvs.StreamTracerWithCustomSource(Input=u, SeedSource=seeds, Vectors=["POINTS", "u"])
    lines.IntegrationDirection = "BOTH"
    lines.IntegratorType = "Runge-Kutta 4-5"
    lines.IntegrationStepUnit = "Cell Length"
    lines.InitialStepLength, lines.MinimumStepLength, lines.MaximumStepLength = 0.2, 0.01, 0.5
    lines.MaximumSteps = 4000
    lines.MaximumStreamlineLength = span   # each way: a closed loop (a vortex) drawn about once
    lines.ComputeVorticity = 0
    return lines, n_seeds


def render(pvs, fields, t, args, params):
    """The mirrored field (pale inside), the mirrored streamlines coloured by |u|, the black
    membrane; returns the counts and extents for the report."""
    half = list(fields.GetDataInformation().GetBounds())[:4]
    speed = fields.PointData["velocity"].GetRange(-1)            # |u| over the mesh's nodes
    half_lines, n_seeds = streamlines(pvs, fields, half, args.seeds)
    full = pvs.Reflect(Input=fields, Plane="Y", Center=0.0, CopyInput=1)   # r -> -r, keep r
    mirrored_lines = pvs.Transform(Input=half_lines)           # the lines' image (r -> -r)
    mirrored_lines.Transform.Scale = [1.0, -1.0, 1.0]
    membrane = pvs.Contour(Input=full, ContourBy=["POINTS", "phi"], Isosurfaces=[0.0])
    for source in (full, half_lines, mirrored_lines, membrane):
        source.UpdatePipeline(t)
    bounds = list(full.GetDataInformation().GetBounds())[:4]
    margin = 70                                                  # caption above, colour bar below
    size = args.size or rp.plane_size(bounds, margin=margin)
    view = rp.white_view(pvs, size, t)

    field = pvs.Show(full, view)
    field.Ambient, field.Diffuse = 1.0, 0.0                    # flat colours, no shading
    pvs.ColorBy(field, ("POINTS", "phi"))
    pale = pvs.GetColorTransferFunction("phi")
    pale.RGBPoints = [-1.0, 0.80, 0.88, 0.98, 1.0, 1.0, 1.0, 1.0]   # inside pale blue, outside white
    pale.AutomaticRescaleRangeMode = "Never"
    for lines in (half_lines, mirrored_lines):
        shown = pvs.Show(lines, view)
        pvs.ColorBy(shown, ("POINTS", "u", "Magnitude"))
        shown.LineWidth = 1.5
    velocity_unit, time_unit, eta_note = units(params)
    colour_bar(pvs, view, shown, max(speed[1], 1e-300), f"speed  [{velocity_unit}{eta_note}]")
    rp.show_line(pvs, membrane, view, width=3.0)
    geometry = params.get("geometry", {})
    mirror_line = ("the mirror line y = 0" if geometry.get("coordinates") == "cartesian2d"
                   else "the axis r = 0")
    radius = geometry.get("radius")
    rp.caption(pvs, view, f"t = {t:.4g} {time_unit}: streamlines of u coloured by the speed, "
                          f"membrane phi = 0 black, inside pale; mirrored about {mirror_line}; "
                          f"l the scene's length unit" + (f" (r0 = {radius:g} l)" if radius else ""))
    rp.fit_plane(pvs, view, bounds, size, margin=margin)
    rp.save(pvs, view, args.png, size)
    info = half_lines.GetDataInformation()
    return {"png": args.png, "image_size": list(size), "bounds_reflected": bounds,
            "contour_points": membrane.GetDataInformation().GetNumberOfPoints(),
            "seeds": n_seeds, "streamline_points": info.GetNumberOfPoints(),
            "streamlines": info.GetNumberOfCells(),
            "streamline_bounds": list(info.GetBounds())[:4],
            "streamline_bounds_mirrored": list(mirrored_lines.GetDataInformation().GetBounds())[:4],
            "speed_range": list(speed), "velocity_unit": velocity_unit + eta_note}


def colour_bar(pvs, view, shown, top, title):
    """|u| on a log scale over three decades below its largest value, a bar along the bottom."""
    lut = pvs.GetColorTransferFunction("u")
    lut.ApplyPreset("Viridis (matplotlib)", True)
    lut.UseLogScale = 1
    lut.RescaleTransferFunction(top * 1e-3, top)
    lut.AutomaticRescaleRangeMode = "Never"
    bar = pvs.GetScalarBar(lut, view)
    bar.Title, bar.ComponentTitle = title, ""
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    bar.Orientation, bar.WindowLocation = "Horizontal", "Lower Center"
    bar.ScalarBarLength = 0.6
    bar.AutomaticLabelFormat, bar.LabelFormat, bar.RangeLabelFormat = 0, "%.0e", "%.1e"
    shown.SetScalarBarVisibility(view, True)


if __name__ == "__main__":
    # run from the module, not __main__: ParaView's programmable filter sets itself up in
    # __main__'s namespace (a star import of VTK's numpy algorithms: max, min, ...)
    import render_flow
    sys.exit(render_flow.main(sys.argv[1:]))
