"""One-call glue: scene nodes -> ``CineStudy``, and an analysis result -> scene nodes.

Both functions take plain objects (MRML nodes, an analysis result with
``frame_grids()``, ``surfaces()`` and ``curves`` such as
:func:`sdm_logic.results.viewable` gives) and never import ``slicer``, so
they run against the MRML classes of the ``slicer-core`` wheel as well as inside
the Slicer application.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sdm_logic.errors import InputError
from sdm_logic.imageio import BLOOD_POOL, MYOCARDIUM, CineStudy

from .charts import (
    chart_series,
    curve_rows,
    curves_table,
    peaks_table,
    select_chart_component,
    strain_chart,
)
from .coords import LPS_FROM_RAS, flip_points, node_to_world, numpy_to_matrix
from .inputs import (
    labelmap_from_planes,
    labels_from_labelmap,
    labels_from_segmentation,
    planes_from_sequence,
    rv_insertion_from_markups,
    sequence_from_planes,
    volume_grid,
)
from .outputs import (
    color_legend,
    find_browser,
    model_sequence,
    put_in_folder,
    remove_nodes,
    show_component,
    strain_color_table,
    synchronize,
)

__all__ = ["SDMOutputs", "StudyNodes", "study_to_scene", "study_from_nodes", "add_result",
           "select_component", "remove_result", "linked_outputs"]

LINKS = {"endo_sequence": "sdmEndocardium", "epi_sequence": "sdmEpicardium",
         "curves": "sdmCurves", "peaks": "sdmPeaks", "chart": "sdmChart"}
"""Node reference roles from the mesh sequence to the other outputs of its analysis."""


@dataclass
class SDMOutputs:
    """The scene nodes one analysis produced (all in the same scene)."""

    mesh_sequence: object
    endo_sequence: object
    epi_sequence: object
    browser: object
    mesh: object | None
    endo: object | None
    epi: object | None
    color_table: object
    curves: object
    peaks: object
    chart: object
    legend: object | None = None
    folder: int = 0
    """Subject hierarchy folder item holding the nodes of this analysis (0 = none)."""

    def nodes(self) -> list:
        """All output nodes (proxies included when they exist)."""
        return [n for k, n in vars(self).items() if n is not None and k != "folder"]


def _cine_to_world(scene, sequence) -> np.ndarray:
    browser = find_browser(scene, sequence)
    proxy = browser.GetProxyNode(sequence) if browser is not None else None
    return np.eye(4) if proxy is None else node_to_world(proxy)


def _reference_volume(scene, sequence, to_world: np.ndarray):
    """A temporary scene volume with the cine's world grid (for segmentation export)."""
    item = sequence.GetNthDataNode(0)
    grid = volume_grid(item, to_world=to_world)
    reference = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode", "SDM temporary reference")
    reference.SetAndObserveImageData(item.GetImageData())
    reference.SetIJKToRASMatrix(numpy_to_matrix(LPS_FROM_RAS @ grid.ijk_to_lps))
    return reference


def _plane_labels(scene, sequence, labels_node, planes, to_world, export, labels) -> None:
    grid = volume_grid(sequence.GetNthDataNode(0), to_world=to_world)
    if labels_node.IsA("vtkMRMLSegmentationNode"):
        if export is None:
            raise InputError(
                "a segmentation needs an exporter (Slicer's "
                "vtkSlicerSegmentationsModuleLogic.ExportSegmentsToLabelmapNode)"
            )
        reference = _reference_volume(scene, sequence, to_world)
        try:
            array = labels_from_segmentation(
                scene, labels_node, reference, export=export,
                myocardium_label=labels[0], blood_pool_label=labels[1],
            )
        finally:
            scene.RemoveNode(reference)
    elif labels_node.IsA("vtkMRMLScalarVolumeNode"):
        array = labels_from_labelmap(labels_node, grid)
    else:
        raise InputError(
            f"'{labels_node.GetName()}' is a {labels_node.GetClassName()}; ED labels must be a "
            "segmentation or a label map volume"
        )
    for k, plane in enumerate(planes):
        plane.labels = array[k]


@dataclass
class StudyNodes:
    """The input nodes of one study (what :func:`study_from_nodes` reads)."""

    cine: object
    labels: object
    long_axis: list
    rv_insertion: object | None


def study_to_scene(scene, study: CineStudy, *, name: str = "") -> StudyNodes:
    """Put a study in the scene as Slicer's inputs: volume sequences, label maps, an RV point.

    Parameters
    ----------
    scene : vtkMRMLScene
    study : CineStudy
        SA planes become one volume sequence (slices stacked) with its label
        map; each LA plane its own sequence and label map.
    name : str
        Prefix of the node names (``"<name>SA cine"``, ``"<name>LA1 labels"`` ...).

    Returns
    -------
    StudyNodes
    """
    times = study.frame_times
    cine = sequence_from_planes(scene, study.sa_planes, times, name=f"{name}SA cine")
    labels = labelmap_from_planes(scene, study.sa_planes, name=f"{name}SA labels")
    long_axis = [(sequence_from_planes(scene, [p], times, name=f"{name}LA{k} cine"),
                  labelmap_from_planes(scene, [p], name=f"{name}LA{k} labels"))
                 for k, p in enumerate(study.la_planes, start=1)]
    rv = None
    if study.rv_insertion is not None:
        rv = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", f"{name}RV insertion")
        rv.AddControlPoint(*flip_points(np.asarray(study.rv_insertion, float)))
    return StudyNodes(cine, labels, long_axis, rv)


def _cine_planes(scene, sequence, labels_node, kind_name, times, export, values,
                 frame_interval):
    """Planes (with ED labels when given) of one cine; its frame times must equal ``times``."""
    kind, name = kind_name
    to_world = _cine_to_world(scene, sequence)
    planes, found = planes_from_sequence(sequence, kind=kind, name=name, to_world=to_world,
                                         frame_interval=frame_interval)
    if times is not None and (found.shape != times.shape
                              or not np.allclose(found, times, atol=1e-6)):
        raise InputError(
            f"cine '{sequence.GetName()}' has {found.size} frames at other times than the first "
            f"short-axis cine ({times.size} frames); all cines must share frames")
    if labels_node is not None:
        _plane_labels(scene, sequence, labels_node, planes, to_world, export, values)
    return planes, found


def study_from_nodes(
    scene,
    cine,
    labels,
    *,
    long_axis: Sequence[tuple] = (),
    rv_insertion=None,
    export: Callable | None = None,
    frame_interval: float | None = None,
    myocardium_label: int = MYOCARDIUM,
    blood_pool_label: int = BLOOD_POOL,
    name: str | None = None,
) -> CineStudy:
    """Gather a :class:`CineStudy` from scene nodes.

    Parameters
    ----------
    scene : vtkMRMLScene
    cine : vtkMRMLSequenceNode or list of vtkMRMLSequenceNode
        Short-axis cine, a sequence of scalar volumes (slices base to apex), or
        one sequence per SA slice (2D+t each, as many exports give), base to apex.
    labels : labels node or list of labels nodes
        ED myocardium (and blood pool) on the cine grid: a
        vtkMRMLLabelMapVolumeNode or vtkMRMLSegmentationNode, or one per SA
        cine (a single segmentation serves every per-slice cine).
    long_axis : sequence of (vtkMRMLSequenceNode, labels node or None)
        Optional long-axis cines with their ED labels.
    rv_insertion : vtkMRMLMarkupsNode, optional
        Its first control point is the anterior RV insertion point.
    export : callable, optional
        Segmentation exporter, required when a labels node is a segmentation
        (see :func:`inputs.labels_from_segmentation`).
    frame_interval : float, optional
        Time between frames, s, when the cine index is not a time.
    myocardium_label, blood_pool_label : int
        Label values of the label maps (ACDC convention 2 and 3 by default).

    Returns
    -------
    CineStudy
        SA planes then LA planes, LPS geometry, frame 0 = ED.
    """
    values = (myocardium_label, blood_pool_label)
    sa = list(cine) if isinstance(cine, (list, tuple)) else [cine]
    sa_labels = list(labels) if isinstance(labels, (list, tuple)) else [labels] * len(sa)
    if not sa or len(sa_labels) != len(sa) or any(n is None for n in sa_labels):
        raise InputError(
            f"{len(sa)} short-axis cines but {len(sa_labels)} labels nodes; give one labels node "
            "per cine, or one segmentation for all")
    planes, times = [], None
    for k, (sequence, sa_label) in enumerate(zip(sa, sa_labels, strict=True), start=1):
        found, times = _cine_planes(scene, sequence, sa_label, ("SA", "SA" if len(sa) == 1
                                    else f"SA{k}"), times, export, values, frame_interval)
        planes.extend(found)
    for k, (sequence, la_labels) in enumerate(long_axis, start=1):
        found, _ = _cine_planes(scene, sequence, la_labels, ("LA", f"LA{k}"), times, export,
                                values, frame_interval)
        planes.extend(found)
    rv = rv_insertion_from_markups(rv_insertion) if rv_insertion is not None else None
    return CineStudy(
        planes, times, rv, myocardium_label, blood_pool_label, name or sa[0].GetName(),
        {"source": "3D Slicer", "cine": ", ".join(c.GetName() for c in sa)},
    )


def add_result(
    scene,
    result,
    cine,
    *,
    name: str = "SDM",
    component: str = "Ecc",
    sequences_logic=None,
    replace=None,
) -> SDMOutputs:
    """Put an analysis result in the scene, playing with the cine.

    Parameters
    ----------
    scene : vtkMRMLScene
    result : sdm_logic.loaded.LoadedResult
        From :func:`sdm_logic.results.viewable` (an analysis just run) or
        :func:`sdm_logic.loaded.load_result` (an output folder).  Used
        through ``frame_grids()`` (per-frame ``vtkUnstructuredGrid``, LPS),
        ``surfaces()`` (per-frame endocardial and epicardial ``vtkPolyData``
        lists, LPS) and ``curves`` (``StrainCurves``, see :func:`charts.curve_rows`).
    cine : vtkMRMLSequenceNode or None
        The analyzed cine; its index values index the output sequences, which
        play in its browser.  None (a result loaded from disk): the frame
        times (``result.frame_times``, s) index them, in a new browser.
    name : str
        Prefix of the node names and name of the subject hierarchy folder.
    component : str
        Strain component shown first.
    sequences_logic : vtkSlicerSequencesLogic, optional
        Creates the proxy (displayed) nodes immediately.
    replace : vtkMRMLSequenceNode, optional
        Mesh sequence of an earlier :func:`add_result`: its outputs are removed
        once the new ones are in the scene (a re-run replaces its own nodes).

    Returns
    -------
    SDMOutputs
        The mesh sequence references the other outputs (roles :data:`LINKS`),
        so the links survive a scene save and load.
    """
    if replace is not None:
        linked_outputs(replace)  # refuse a node that is not an SDM result before adding anything
    grids = list(result.frame_grids())
    index, unit = _frame_index(result, cine, len(grids))
    endo, epi = result.surfaces()
    sequences = [model_sequence(scene, list(meshes), index, name=f"{name} {part}",
                                active_scalar=component, **unit)
                 for meshes, part in ((grids, "mesh"), (endo, "endocardium"), (epi, "epicardium"))]
    primary = cine if cine is not None else sequences[0]
    browser = synchronize(scene, primary, sequences, sequences_logic=sequences_logic)
    colors = strain_color_table(scene)
    proxies = [browser.GetProxyNode(s) for s in sequences]
    for proxy, sequence, visible in zip(proxies, sequences, (1, 0, 0), strict=True):
        if proxy is not None:
            show_component(proxy, sequence, colors, component)
            proxy.GetDisplayNode().SetVisibility(visible)
    legend = color_legend(scene, proxies[0], component) if proxies[0] is not None else None
    table, rows = curve_rows(result.curves)
    curves = curves_table(scene, table, name=f"{name} strain curves")
    peaks = peaks_table(scene, rows, name=f"{name} peak strains")
    chart = strain_chart(scene, curves, name=f"{name} strain", component=component)
    out = SDMOutputs(*sequences, browser, *proxies, colors, curves, peaks, chart, legend)
    for attribute, role in LINKS.items():
        sequences[0].SetNodeReferenceID(role, getattr(out, attribute).GetID())
    out.folder = _folder(scene, name, [*sequences, *proxies, curves, peaks, chart,
                                       *chart_series(chart)])
    if replace is not None:
        remove_result(scene, replace)
    return out


def _frame_index(result, cine, frames: int) -> tuple[list[str], dict]:
    """Index values and index name/unit of the output sequences."""
    if cine is None:
        times = np.asarray(result.frame_times, float)
        if times.shape != (frames,):
            raise InputError(f"the result has {frames} frames but {times.size} frame times")
        return [repr(float(t)) for t in times], {"index_name": "time", "index_unit": "s"}
    count = cine.GetNumberOfDataNodes()
    if frames != count:
        raise InputError(f"the result has {frames} frames but cine '{cine.GetName()}' {count}")
    index = [cine.GetNthIndexValue(f) for f in range(count)]
    return index, {"index_name": cine.GetIndexName(), "index_unit": cine.GetIndexUnit()}


def _folder(scene, name: str, nodes: Sequence) -> int:
    """A new subject hierarchy folder under the scene holding ``nodes``; its item ID."""
    hierarchy = scene.GetSubjectHierarchyNode()
    folder = hierarchy.CreateFolderItem(hierarchy.GetSceneItemID(), name)
    for node in nodes:
        if node is not None:
            put_in_folder(scene, folder, node)
    return folder


def linked_outputs(mesh_sequence) -> dict:
    """The other outputs of the analysis of ``mesh_sequence``, by ``SDMOutputs`` field name.

    Raises
    ------
    InputError
        When ``mesh_sequence`` is not the mesh sequence of an :func:`add_result`
        (or one of its outputs was deleted).
    """
    linked = {attribute: mesh_sequence.GetNodeReference(role) for attribute, role in LINKS.items()}
    if any(node is None for node in linked.values()):
        raise InputError(
            f"'{mesh_sequence.GetName()}' is not an SDM mesh sequence (its linked outputs are "
            "missing); choose the mesh sequence an SDM run created"
        )
    return linked


def remove_result(scene, mesh_sequence) -> None:
    """Remove every node of one analysis (and its empty subject hierarchy folder).

    Sequences leave their browser, proxies and plot series go with them; the
    shared color table and the cine's browser stay (a browser made for a
    result loaded from disk goes too).
    """
    linked = linked_outputs(mesh_sequence)
    sequences = [mesh_sequence, linked["endo_sequence"], linked["epi_sequence"]]
    hierarchy = scene.GetSubjectHierarchyNode()
    item = hierarchy.GetItemByDataNode(mesh_sequence)
    folder = hierarchy.GetItemParent(item) if item else 0
    browser = find_browser(scene, mesh_sequence)
    proxies, own_browser = [], []
    if browser is not None:
        proxies = [browser.GetProxyNode(s) for s in sequences]
        if browser.GetMasterSequenceNode() in sequences:  # a result loaded without its cine
            own_browser = [browser]
        else:
            for sequence in sequences:
                browser.RemoveSynchronizedSequenceNode(sequence.GetID())
    # the browser first: while it lives it makes new proxies for the removed ones
    doomed = [*own_browser, *proxies, *chart_series(linked["chart"]), linked["chart"],
              linked["curves"], linked["peaks"], *sequences]
    for node in doomed:  # their items go first: a bare MRML scene does not drop them itself
        item = hierarchy.GetItemByDataNode(node) if node is not None else 0
        if item:
            hierarchy.RemoveItem(item, False, False)
    remove_nodes(scene, doomed)
    if (folder and folder != hierarchy.GetSceneItemID()
            and hierarchy.GetNumberOfItemChildren(folder) == 0):
        hierarchy.RemoveItem(folder, False, False)


def select_component(scene, mesh_sequence, component: str) -> None:
    """Show one strain component on every output of an analysis, its legend and its chart.

    Parameters
    ----------
    scene : vtkMRMLScene
    mesh_sequence : vtkMRMLSequenceNode
        ``SDMOutputs.mesh_sequence`` of an :func:`add_result` call (it references
        the endo/epicardium sequences and the chart).
    component : str
        One of ``Err Ecc Ell Erc Erl Ecl``.
    """
    linked = linked_outputs(mesh_sequence)
    browser = find_browser(scene, mesh_sequence)
    colors = strain_color_table(scene)
    for sequence in (mesh_sequence, linked["endo_sequence"], linked["epi_sequence"]):
        proxy = browser.GetProxyNode(sequence) if browser is not None else None
        if proxy is not None:
            show_component(proxy, sequence, colors, component)
            if sequence is mesh_sequence:
                color_legend(scene, proxy, component)
    select_chart_component(scene, linked["chart"], component)
