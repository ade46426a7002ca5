"""Scene conversion for the SDM Slicer module: MRML nodes <-> ``sdm_logic`` data.

Pure functions over MRML nodes; nothing here imports ``slicer`` or Qt, so the
package runs against the ``slicer-core`` wheel in plain Python as well as in
the Slicer application.  Positions are LPS in ``sdm_logic`` and RAS in the scene.
"""

from .charts import (
    chart_series,
    curve_rows,
    curves_table,
    peaks_table,
    select_chart_component,
    strain_chart,
)
from .colormap import COLOR_TABLE_NAME, diverging_rgb, symmetric_range
from .coords import flip_points, mesh_lps_to_ras
from .inputs import (
    VolumeGrid,
    find_segments,
    labelmap_from_planes,
    labels_from_labelmap,
    labels_from_segmentation,
    planes_from_sequence,
    rv_insertion_from_markups,
    sequence_frame_times,
    sequence_from_planes,
    volume_grid,
)
from .outputs import (
    STRAIN_COMPONENTS,
    color_legend,
    find_browser,
    model_sequence,
    remove_nodes,
    show_component,
    strain_color_table,
    synchronize,
)
from .scene import (
    LINKS,
    SDMOutputs,
    StudyNodes,
    add_result,
    linked_outputs,
    remove_result,
    select_component,
    study_from_nodes,
    study_to_scene,
)

__all__ = [
    "COLOR_TABLE_NAME",
    "LINKS",
    "STRAIN_COMPONENTS",
    "SDMOutputs",
    "StudyNodes",
    "VolumeGrid",
    "add_result",
    "chart_series",
    "color_legend",
    "curve_rows",
    "curves_table",
    "diverging_rgb",
    "find_browser",
    "find_segments",
    "flip_points",
    "labelmap_from_planes",
    "labels_from_labelmap",
    "labels_from_segmentation",
    "linked_outputs",
    "mesh_lps_to_ras",
    "model_sequence",
    "peaks_table",
    "planes_from_sequence",
    "remove_nodes",
    "remove_result",
    "rv_insertion_from_markups",
    "select_chart_component",
    "select_component",
    "sequence_frame_times",
    "sequence_from_planes",
    "show_component",
    "strain_chart",
    "strain_color_table",
    "study_from_nodes",
    "study_to_scene",
    "symmetric_range",
    "synchronize",
    "volume_grid",
]
