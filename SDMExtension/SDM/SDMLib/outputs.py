"""Analysis meshes -> MRML model sequences that play with the cine.

Each frame's ``vtkUnstructuredGrid`` (or surface ``vtkPolyData``) from
``sdm_logic`` is in LPS; model nodes hold RAS meshes in memory, so points and
vector arrays are converted (:func:`coords.mesh_lps_to_ras`) and Slicer's model
storage node writes them back as LPS when the scene is saved.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from vtkmodules.util import numpy_support

from sdm_logic.errors import InputError
from sdm_logic.strain import COMPONENTS

from .colormap import COLOR_TABLE_NAME, diverging_rgb, symmetric_range
from .coords import mesh_lps_to_ras

__all__ = [
    "STRAIN_COMPONENTS",
    "RANGE_ATTRIBUTE",
    "model_sequence",
    "strain_color_table",
    "find_browser",
    "synchronize",
    "show_component",
    "color_legend",
    "remove_nodes",
    "put_in_folder",
]

STRAIN_COMPONENTS = COMPONENTS
"""Point-data strain arrays, Green-Lagrange in the cardiac frame (dimensionless)."""

RANGE_ATTRIBUTE = "SDM.ColorRange."
"""Prefix of the sequence-node attributes holding the color half-range per component."""

_POINT_DATA = 0  # vtkAssignAttribute.POINT_DATA


def model_sequence(
    scene,
    meshes: Sequence,
    index_values: Sequence[str],
    *,
    name: str,
    active_scalar: str = "Ecc",
    index_name: str = "time",
    index_unit: str = "s",
):
    """Store one mesh per frame as a sequence of model nodes.

    Parameters
    ----------
    scene : vtkMRMLScene
        Scene the sequence node is added to.
    meshes : sequence of vtkPointSet
        Per-frame ``vtkUnstructuredGrid`` or ``vtkPolyData`` in LPS (mm), e.g.
        ``result.frame_grids()``.
    index_values : sequence of str
        Index value of each frame; use the cine sequence's own values so that a
        browser synchronizes the two frame by frame.
    name : str
        Node name.
    active_scalar : str
        Point-data array made the active scalars (the one colored).

    Returns
    -------
    vtkMRMLSequenceNode
        With attributes ``SDM.ColorRange.<component>`` (symmetric half-range
        over all frames) for each strain array present.
    """
    if len(meshes) != len(index_values):
        raise InputError(f"{len(meshes)} meshes but {len(index_values)} index values")
    if not meshes:
        raise InputError("no meshes to store; the analysis returned no frames")
    sequence = scene.AddNewNodeByClass("vtkMRMLSequenceNode", name)
    sequence.SetIndexName(index_name)
    sequence.SetIndexUnit(index_unit)
    sequence.SetIndexType(sequence.NumericIndex)
    peaks: dict[str, list[float]] = {}
    for f, (mesh, value) in enumerate(zip(meshes, index_values, strict=True)):
        ras = mesh_lps_to_ras(mesh)
        point_data = ras.GetPointData()
        if point_data.GetArray(active_scalar) is None:
            raise InputError(
                f"frame {f} has no point-data array '{active_scalar}'; arrays present: "
                f"{[point_data.GetArrayName(k) for k in range(point_data.GetNumberOfArrays())]}"
            )
        point_data.SetActiveScalars(active_scalar)
        for component in STRAIN_COMPONENTS:
            array = point_data.GetArray(component)
            if array is not None:
                peaks.setdefault(component, []).append(
                    float(np.nanmax(np.abs(numpy_support.vtk_to_numpy(array))))
                )
        model = scene.CreateNodeByClass("vtkMRMLModelNode")
        model.SetName(f"{name}_{f:04d}")
        model.SetAndObserveMesh(ras)
        sequence.SetDataNodeAtValue(model, str(value))
        model.UnRegister(None)
    for component, values in peaks.items():
        sequence.SetAttribute(RANGE_ATTRIBUTE + component, repr(symmetric_range(values)))
    return sequence


def strain_color_table(scene, *, n: int = 256):
    """The module's diverging color table node, created once per scene.

    Returns
    -------
    vtkMRMLColorTableNode
        ``n`` colors of :func:`colormap.diverging_rgb`, low (blue) to high (red).
    """
    existing = scene.GetFirstNodeByName(COLOR_TABLE_NAME)
    if existing is not None and existing.IsA("vtkMRMLColorTableNode"):
        return existing
    table = scene.CreateNodeByClass("vtkMRMLColorTableNode")
    table.SetName(COLOR_TABLE_NAME)
    table.SetTypeToUser()
    table.SetNumberOfColors(n)
    table.GetLookupTable().SetTableRange(0, n - 1)
    for k, (r, g, b) in enumerate(diverging_rgb(n)):
        table.SetColor(k, f"strain {k}", float(r), float(g), float(b), 1.0)
    scene.AddNode(table)
    table.UnRegister(None)
    return table


def find_browser(scene, sequence):
    """The first sequence browser that plays ``sequence``, or None."""
    browsers = scene.GetNodesByClass("vtkMRMLSequenceBrowserNode")
    try:
        for k in range(browsers.GetNumberOfItems()):
            browser = browsers.GetItemAsObject(k)
            if browser.IsSynchronizedSequenceNode(sequence, True):
                return browser
    finally:
        browsers.UnRegister(None)
    return None


def synchronize(scene, cine_sequence, sequences: Sequence, *, sequences_logic=None):
    """Make the cine's browser play ``sequences`` with it.

    Parameters
    ----------
    scene : vtkMRMLScene
    cine_sequence : vtkMRMLSequenceNode
        The input cine; its browser is reused (or created when it has none).
    sequences : sequence of vtkMRMLSequenceNode
        Output sequences indexed by the cine's index values.
    sequences_logic : vtkSlicerSequencesLogic, optional
        When given, proxy nodes are created right away (Slicer's Sequences
        module does it on its own when the browser is modified).

    Returns
    -------
    vtkMRMLSequenceBrowserNode
    """
    browser = find_browser(scene, cine_sequence)
    if browser is None:
        browser = scene.AddNewNodeByClass(
            "vtkMRMLSequenceBrowserNode", f"{cine_sequence.GetName()} browser"
        )
        browser.SetAndObserveMasterSequenceNodeID(cine_sequence.GetID())
    for sequence in sequences:
        if not browser.IsSynchronizedSequenceNode(sequence, True):
            browser.AddSynchronizedSequenceNode(sequence)
        browser.SetSaveChanges(sequence, False)
    if sequences_logic is not None:
        sequences_logic.UpdateProxyNodesFromSequences(browser)
    return browser


def show_component(model, sequence, color_table, component: str) -> None:
    """Color a (proxy) model node by one strain component on the diverging table.

    The color range is ``[-R, R]`` with ``R`` from the sequence's
    ``SDM.ColorRange.<component>`` attribute, so zero strain is neutral gray.

    Parameters
    ----------
    model : vtkMRMLModelNode
        The browser's proxy node of ``sequence``.
    sequence : vtkMRMLSequenceNode
        Model sequence made by :func:`model_sequence`.
    color_table : vtkMRMLColorTableNode
        From :func:`strain_color_table`.
    component : str
        One of :data:`STRAIN_COMPONENTS`.
    """
    half = sequence.GetAttribute(RANGE_ATTRIBUTE + component)
    if half is None:
        raise InputError(
            f"sequence '{sequence.GetName()}' has no strain array '{component}'; "
            f"choose one of {STRAIN_COMPONENTS}"
        )
    if model.GetDisplayNode() is None:
        model.CreateDefaultDisplayNodes()
    display = model.GetDisplayNode()
    display.SetActiveScalar(component, _POINT_DATA)
    display.SetAndObserveColorNodeID(color_table.GetID())
    display.SetScalarRangeFlag(display.UseManualScalarRange)
    display.SetScalarRange(-float(half), float(half))
    display.SetScalarVisibility(True)


def color_legend(scene, model, component: str):
    """The color legend of a (proxy) model node's strain coloring, created once.

    The legend follows the color table and range of the model's display node
    (see :func:`show_component`); its title names ``component``.

    Returns
    -------
    vtkMRMLColorLegendDisplayNode or None
        None when the scene does not know the legend class (a bare MRML scene
        without Slicer's Colors module).
    """
    legends = [model.GetNthDisplayNode(k) for k in range(model.GetNumberOfDisplayNodes())]
    legends = [n for n in legends if n is not None and n.IsA("vtkMRMLColorLegendDisplayNode")]
    if legends:
        legend = legends[0]
    else:
        legend = scene.CreateNodeByClass("vtkMRMLColorLegendDisplayNode")
        if legend is None:
            return None
        legend.SetName(f"{model.GetName()} legend")
        scene.AddNode(legend)
        legend.UnRegister(None)
        primary = model.GetDisplayNode()
        model.AddAndObserveDisplayNodeID(legend.GetID())
        legend.SetAndObservePrimaryDisplayNode(primary)
        legend.SetLabelFormat("%.2f")
    legend.SetTitleText(f"{component} strain")
    legend.SetVisibility(True)
    return legend


def remove_nodes(scene, nodes: Sequence) -> None:
    """Remove nodes from the scene together with their display and storage nodes."""
    doomed = []
    for node in nodes:
        if node is None or node in doomed:
            continue
        for getter, count in (("GetNthDisplayNode", "GetNumberOfDisplayNodes"),
                              ("GetNthStorageNode", "GetNumberOfStorageNodes")):
            if hasattr(node, count):
                doomed += [getattr(node, getter)(k) for k in range(getattr(node, count)())]
        doomed.append(node)
    for node in doomed:
        if node is not None and node.GetScene() is scene:
            scene.RemoveNode(node)


def put_in_folder(scene, folder: int, node) -> None:
    """Make ``node``'s subject hierarchy item a child of ``folder`` (created if missing)."""
    hierarchy = scene.GetSubjectHierarchyNode()
    item = hierarchy.GetItemByDataNode(node)
    if item:
        hierarchy.SetItemParent(item, folder)
    else:
        hierarchy.CreateItem(folder, node)
