"""Render the scene the SDM module builds, from its MRML nodes (README "Use in 3D Slicer" figure).

Not a screenshot of the Slicer application: the scene is built with the
module's own scene code (``SDMLib``) on the MRML classes of the ``slicer-core``
wheel, exactly as ``SDMLogic.run`` builds it (phantom inputs as volume
sequences and label maps, ``study_from_nodes``, ``sdm_logic.analyze``,
``add_result``), the browser is set to end-systole, and then every pixel comes
from those nodes: the 3D view draws the mesh proxy's display-node output
(color table, scalar range and point-data scalars the display node selects)
with the color legend node's title and label format, on top of the cine
proxy's mid SA slice at the same frame; the plot view draws the chart's plot
series nodes (their table columns, colors and line widths, the chart's
titles).  VTK renders off-screen, matplotlib lays out the two views.

Usage (in the slicer-core environment, see ``docs/slicer.md`` *Testing*)::

    python SDMExtension/Utilities/render_scene.py docs/images/slicer_scene.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "SDM"))


def build_scene(component: str = "Ecc"):
    """The phantom analyzed into a slicer-core scene; (scene, outputs, cine, sequences logic)."""
    import SDMLib
    import slicer

    from sdm_logic.phantom import PhantomParameters, simulate
    from sdm_logic.pipeline import SDMParameters, analyze
    from sdm_logic.results import viewable

    scene = slicer.vtkMRMLScene()
    logic = slicer.vtkSlicerSequencesLogic()
    logic.SetMRMLScene(scene)
    scene.RegisterNodeClass(slicer.vtkMRMLColorLegendDisplayNode())
    phantom = simulate(PhantomParameters(), seed=0)
    nodes = SDMLib.study_to_scene(scene, phantom.study)
    study = SDMLib.study_from_nodes(scene, nodes.cine, nodes.labels, long_axis=nodes.long_axis,
                                    rv_insertion=nodes.rv_insertion)
    result = analyze(study, params=SDMParameters())
    out = SDMLib.add_result(scene, viewable(result), nodes.cine, name=f"SDM {nodes.cine.GetName()}",
                            component=component, sequences_logic=logic)
    return scene, out, nodes.cine, logic


def _slice_actor(volume):
    """The mid slice of a scalar volume node as a textured plane in RAS (gray, auto window)."""
    import vtk
    from vtkmodules.util import numpy_support

    image = volume.GetImageData()
    dims = image.GetDimensions()
    values = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(dims[::-1])
    k = dims[2] // 2
    plane = vtk.vtkImageData()
    plane.SetDimensions(dims[0], dims[1], 1)
    lo, hi = np.percentile(values, [1, 99])
    gray = np.clip((values[k] - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)
    plane.GetPointData().SetScalars(numpy_support.numpy_to_vtk(gray.ravel(), deep=True))
    matrix = vtk.vtkMatrix4x4()
    volume.GetIJKToRASMatrix(matrix)
    shift = vtk.vtkTransform()
    shift.SetMatrix(matrix)
    shift.Translate(0, 0, k)
    actor = vtk.vtkImageActor()
    actor.GetMapper().SetInputData(plane)
    actor.SetUserTransform(shift)
    return actor


def render_3d(out, cine_proxy, size=(760, 640)) -> np.ndarray:
    """The 3D view (RGB array) from the mesh proxy's display and legend nodes."""
    import vtk
    from vtkmodules.util import numpy_support

    display = out.mesh.GetDisplayNode()
    mapper = vtk.vtkDataSetMapper()
    mapper.SetInputData(display.GetOutputMesh())
    mapper.SetLookupTable(display.GetColorNode().GetLookupTable())
    mapper.SetScalarRange(*display.GetScalarRange())
    mapper.SetScalarModeToUsePointData()
    mapper.ScalarVisibilityOn()
    mesh = vtk.vtkActor()
    mesh.SetMapper(mapper)
    mesh.GetProperty().SetAmbient(0.3)
    bar = vtk.vtkScalarBarActor()
    bar.SetLookupTable(mapper.GetLookupTable())
    bar.SetTitle(out.legend.GetTitleText())
    bar.SetLabelFormat(out.legend.GetLabelFormat())
    bar.SetNumberOfLabels(5)
    bar.SetPosition(0.86, 0.1)
    bar.SetWidth(0.1)
    bar.SetHeight(0.8)
    renderer = vtk.vtkRenderer()
    renderer.SetBackground(0.76, 0.76, 0.9)  # Slicer's default 3D view background
    renderer.SetBackground2(0.1, 0.1, 0.3)
    renderer.GradientBackgroundOn()
    renderer.AddActor(mesh)
    renderer.AddActor(_slice_actor(cine_proxy))
    renderer.AddActor2D(bar)
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetSize(*size)
    window.AddRenderer(renderer)
    bounds = np.array(display.GetOutputMesh().GetBounds()).reshape(3, 2)
    center = bounds.mean(axis=1)
    camera = renderer.GetActiveCamera()
    camera.SetFocalPoint(*center)
    camera.SetPosition(*(center + [0.0, 4.0 * np.ptp(bounds, axis=1).max(), 0.0]))  # anterior
    camera.SetViewUp(0.0, 0.0, 1.0)
    renderer.ResetCameraClippingRange()
    window.Render()
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.Update()
    image = grab.GetOutput()
    w, h, _ = image.GetDimensions()
    rgb = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(h, w, -1)
    return rgb[::-1, :, :3]


def plot_chart(ax, chart) -> None:
    """Draw a plot chart node's series (x/y columns of their table, color, width) on ``ax``."""
    from vtkmodules.util import numpy_support

    for k in range(chart.GetNumberOfPlotSeriesNodes()):
        series = chart.GetNthPlotSeriesNode(k)
        table = series.GetTableNode().GetTable()
        x = numpy_support.vtk_to_numpy(table.GetColumnByName(series.GetXColumnName()))
        y = numpy_support.vtk_to_numpy(table.GetColumnByName(series.GetYColumnName()))
        ax.plot(1000 * x, y, color=series.GetColor(), lw=series.GetLineWidth() / 2,
                label=series.GetYColumnName().split(" ", 1)[0])
    ax.set_title(chart.GetTitle())
    ax.set_xlabel("time (ms)")
    ax.set_ylabel(chart.GetYAxisTitle())
    ax.legend(fontsize=6, ncol=4, loc="lower right")
    ax.grid(alpha=0.3)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="PNG to write")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from vtkmodules.util import numpy_support

    scene, out, cine, logic = build_scene()
    ecc = numpy_support.vtk_to_numpy(out.curves.GetTable().GetColumnByName("global Ecc"))
    es = int(np.argmin(ecc))
    out.browser.SetSelectedItemNumber(es)
    logic.UpdateProxyNodesFromSequences(out.browser)
    view = render_3d(out, out.browser.GetProxyNode(cine))
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5), width_ratios=(1.1, 1))
    left.imshow(view)
    left.set_axis_off()
    left.set_title(f"3D view: {out.mesh.GetName()} at frame {es} (end-systole)")
    plot_chart(right, out.chart)
    right.axvline(1000 * float(out.curves.GetTable().GetValue(es, 0).ToDouble()), color="gray",
                  ls=":")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}: {scene.GetNumberOfNodes()} nodes in the scene, ES frame {es}")


if __name__ == "__main__":
    main()
