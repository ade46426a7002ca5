"""Render an SDM strain mesh off-screen as Slicer shows it (README picture).

The mesh is converted to RAS and colored by one strain component on the
module's own diverging color table (``SDMLib.colormap``) with the same
symmetric range, seen from anterior like Slicer's default 3D view.

Usage::

    python SDMExtension/Utilities/render_mesh.py docs/images/slicer_mesh.png  # phantom
    python SDMExtension/Utilities/render_mesh.py out.png --synthetic          # no pipeline
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "SDM"))

from SDMLib.colormap import diverging_rgb, symmetric_range  # noqa: E402
from SDMLib.coords import mesh_lps_to_ras  # noqa: E402


def _phantom_result():
    from sdm_logic.phantom import PhantomParameters, simulate
    from sdm_logic.pipeline import SDMParameters, analyze
    from sdm_logic.results import viewable

    phantom = simulate(PhantomParameters(), seed=0)
    return viewable(analyze(phantom.study, params=SDMParameters())), "phantom"


def _synthetic_result():
    from synthetic_lv import SyntheticResult  # next to this script

    return SyntheticResult(n_frames=9), "synthetic LV"


def render(result, label: str, out: Path, *, component: str = "Ecc") -> None:
    """Render the end-systolic frame (most negative global Ecc) of ``result`` to ``out``.

    Left: the whole mesh seen from anterior.  Right: a mid-ventricular slab
    (a fifth of the long-axis length) seen from the base, showing the wall.
    """
    import pyvista as pv
    from matplotlib.colors import ListedColormap

    from sdm_logic.strain import COMPONENTS

    grids = result.frame_grids()
    curves = result.curves
    frame = int(curves.peak_frame[curves.labels.index("global"), COMPONENTS.index("Ecc")])
    mesh = pv.wrap(mesh_lps_to_ras(grids[frame]))
    half = symmetric_range([np.abs(g.point_data[component]).max() for g in grids])
    center = np.array(mesh.center)
    # long axis: main direction of the ventricle's points (RAS)
    axis = np.linalg.svd(mesh.points - mesh.points.mean(axis=0), full_matrices=False)[2][0]
    extent = np.ptp((mesh.points - center) @ axis)
    slab = mesh.clip(normal=axis, origin=center + 0.1 * extent * axis).clip(
        normal=-axis, origin=center - 0.1 * extent * axis)
    style = {"scalars": component, "cmap": ListedColormap(diverging_rgb(256)),
             "clim": (-half, half), "show_scalar_bar": False, "ambient": 0.35, "diffuse": 0.7}
    plotter = pv.Plotter(off_screen=True, shape=(1, 2), window_size=(1200, 600), border=False)
    distance = 1.8 * mesh.length
    for col, (data, view, up, title) in enumerate((
            (mesh, np.array([0.0, 1.0, 0.0]), (0, 0, 1), "whole mesh, anterior view"),
            (slab, axis, tuple(np.cross(axis, [1.0, 0.0, 0.0])), "mid-ventricular slab"))):
        plotter.subplot(0, col)
        plotter.set_background("black")
        plotter.add_mesh(data, **style)
        plotter.add_text(title, font_size=10, color="white")
        plotter.camera_position = [tuple(center + distance * view), tuple(center), up]
    plotter.subplot(0, 1)
    plotter.add_scalar_bar(title=component, color="white", vertical=True, position_x=0.86,
                           position_y=0.15, width=0.08, height=0.7)
    time = curves.frame_times[frame]
    plotter.subplot(0, 0)
    plotter.add_text(f"\n{label}, frame {frame} (t = {1000 * time:.0f} ms)", font_size=10,
                     color="white")
    out.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(out))
    plotter.close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="PNG to write")
    parser.add_argument("--synthetic", action="store_true",
                        help="render the analytic synthetic LV instead of the analyzed phantom")
    parser.add_argument("--component", default="Ecc", help="strain component (default Ecc)")
    args = parser.parse_args(argv)
    result, label = _synthetic_result() if args.synthetic else _phantom_result()
    render(result, label, args.out, component=args.component)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
