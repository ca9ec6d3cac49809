"""Open a run's XDMF sidecar in ParaView, headless: a screenshot, or the cell values.

What it shows: that ``run.xdmf`` beside ``run.h5`` opens in ParaView as it is: the
chosen field (|v| for v) on the cells of the last stored time (or the time T, s), the box
outlined, seen from an oblique angle, with a colour bar and the time; with ``--dump``, the
time and the cell values of eps and v as ParaView read them, for every stored time (the
test in tests/integration/test_xdmf.py compares them with the HDF5 file).

How to run (under ParaView's pvpython, ``apt-get install paraview xvfb``, not under the
project's Python; xvfb-run gives the X server ParaView renders on):

    xvfb-run -a pvpython examples/paraview_run.py run.xdmf out.png [--field v|eps] [--time T]
    pvpython examples/paraview_run.py run.xdmf --dump values.json

How long it takes: about 10 s for a screenshot of the 5.6 mm paper box
(docs/figures/paraview-run.png), most of it ParaView's start.
"""

import argparse
import json
import os

from paraview import servermanager as sm
from paraview import simple
from vtk.numpy_interface import dataset_adapter as dsa


def _read(path):
    # an absolute path: with a bare file name ParaView 5.11 resolves the HDF5 file wrongly
    reader = simple.Xdmf3ReaderT(registrationName="run", FileName=[os.path.abspath(path)])
    reader.UpdatePipelineInformation()
    return reader, list(reader.TimestepValues or [0.0])


def dump(path, out):
    """Write {"times": [...], "eps": [[...] per time], "v": [[[vx, vy, vz], ...] ...],
    "centres": [[x, y, z] per cell]} as ParaView reads the sidecar."""
    reader, times = _read(path)
    result = {"times": times, "eps": [], "v": []}
    centres = simple.CellCenters(Input=reader)
    for t in times:
        reader.UpdatePipeline(t)
        data = dsa.WrapDataObject(sm.Fetch(reader))
        block = data.CellData
        for name in ("eps", "v"):
            arr = block[name]
            if hasattr(arr, "Arrays"):  # a composite dataset: one block
                arr = arr.Arrays[0]
            result[name].append(arr.tolist() if arr is not None else None)
        if "centres" not in result:
            centres.UpdatePipeline(t)
            pts = dsa.WrapDataObject(sm.Fetch(centres)).Points
            if hasattr(pts, "Arrays"):
                pts = pts.Arrays[0]
            result["centres"] = pts.tolist()
    with open(out, "w") as f:
        json.dump(result, f)


def screenshot(path, out, field="v", time=None):
    """Render ``field`` on the cells at ``time`` (default: the last stored time)."""
    reader, times = _read(path)
    t = times[-1] if time is None else min(times, key=lambda s: abs(s - time))
    view = simple.CreateView("RenderView")
    view.ViewSize = [1200, 800]
    view.UseColorPaletteForBackground = 0  # else the palette overrides Background
    view.Background = [1.0, 1.0, 1.0]
    view.OrientationAxesVisibility = 1
    view.OrientationAxesLabelColor = [0.0, 0.0, 0.0]
    view.ViewTime = t
    display = simple.Show(reader, view)
    display.Representation = "Surface With Edges"
    display.EdgeColor = [0.3, 0.3, 0.3]
    simple.ColorBy(display, ("CELLS", field, "Magnitude" if field == "v" else None))
    lut = simple.GetColorTransferFunction(field)
    display.RescaleTransferFunctionToDataRange(True, False)
    display.SetScalarBarVisibility(view, True)
    bar = simple.GetScalarBar(lut, view)
    bar.Title = "|v| (m/s)" if field == "v" else "eps"
    bar.ComponentTitle = ""
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    outline = simple.Show(simple.Outline(Input=reader), view)
    outline.DiffuseColor = [0.0, 0.0, 0.0]
    text = simple.Text(registrationName="time")
    text.Text = f"t = {t:.4g} s"
    label = simple.Show(text, view)
    label.Color = [0.0, 0.0, 0.0]
    label.WindowLocation = "Upper Left Corner"
    view.CameraPosition = [1.0, -1.0, 0.8]
    view.CameraViewUp = [0.0, 0.0, 1.0]
    view.ResetCamera()
    simple.Render(view)
    simple.SaveScreenshot(out, view, ImageResolution=[1200, 800])


def main():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("xdmf")
    p.add_argument("png", nargs="?")
    p.add_argument("--field", default="v", choices=("v", "eps"))
    p.add_argument("--time", type=float, default=None)
    p.add_argument("--dump", default=None)
    args = p.parse_args()
    if args.dump:
        dump(args.xdmf, args.dump)
    if args.png:
        screenshot(args.xdmf, args.png, args.field, args.time)


if __name__ == "__main__":
    main()
