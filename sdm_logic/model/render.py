"""Off-screen render of a meshless model with the contours it was fitted to."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .build import MeshlessModel

__all__ = ["render_model"]


def render_model(
    model: MeshlessModel, path: str | Path, *, window_size: tuple[int, int] = (1400, 700)
) -> Path:
    """Save a PNG of the fitted surfaces, the model points and the contour points.

    Left: the fitted epicardium (translucent) and endocardium with the
    endocardial (red) and epicardial (blue) contour points.  Right: a slab of
    the model points (gray) and control points (orange) through the long axis,
    over the far half of the fitted epicardium.

    Parameters
    ----------
    model : MeshlessModel
    path : str or Path
        Output PNG.
    window_size : tuple of int
        Image size in pixels.

    Returns
    -------
    Path
    """
    import pyvista as pv

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter = pv.Plotter(off_screen=True, shape=(1, 2), window_size=window_size)
    plotter.set_background("white")
    plotter.subplot(0, 0)
    plotter.add_mesh(model.epi, color="tan", opacity=0.35, smooth_shading=True)
    plotter.add_mesh(model.endo, color="firebrick", opacity=0.8, smooth_shading=True)
    plotter.add_points(
        model.contours.endo, color="red", point_size=4, render_points_as_spheres=True
    )
    plotter.add_points(
        model.contours.epi, color="blue", point_size=4, render_points_as_spheres=True
    )
    plotter.add_text("fitted surfaces + contour points", font_size=10, color="black")
    plotter.subplot(0, 1)
    side = np.cross(model.long_axis, np.eye(3)[np.argmin(np.abs(model.long_axis))])
    side /= np.linalg.norm(side)
    keep = np.abs((model.points - model.base_center) @ side) < 2 * model.spacing
    lattice = np.ones(model.n_points, bool)
    lattice[model.control_idx] = False
    plotter.add_points(
        model.points[keep & lattice], color="dimgray", point_size=5, render_points_as_spheres=True
    )
    if len(model.control_idx):
        ctrl = model.points[model.control_idx]
        plotter.add_points(
            ctrl[keep[model.control_idx]],
            color="orange",
            point_size=8,
            render_points_as_spheres=True,
        )
    plotter.add_mesh(
        model.epi.clip(normal=side, origin=model.base_center - 2 * model.spacing * side),
        color="tan",
        opacity=0.25,
    )
    plotter.add_text(
        f"model points: slab through the long axis ({model.n_points} in all)",
        font_size=10,
        color="black",
    )
    plotter.link_views()
    plotter.camera_position = _view(model)
    plotter.screenshot(str(path))
    plotter.close()
    return path


def _view(model: MeshlessModel) -> list:
    """Oblique view: long axis vertical on screen, base up."""
    center = 0.5 * (model.apex + model.base_center)
    length = float(np.linalg.norm(model.base_center - model.apex))
    side = np.cross(model.long_axis, np.eye(3)[np.argmin(np.abs(model.long_axis))])
    side /= np.linalg.norm(side)
    eye = center + 3.2 * length * (0.85 * side + 0.35 * np.cross(model.long_axis, side))
    return [tuple(eye), tuple(center), tuple(model.long_axis)]
