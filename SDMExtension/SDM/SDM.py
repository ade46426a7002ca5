"""SDM: myocardial strain from tagged cine MRI with sparse deformable models (3D Slicer module).

The widget only wires the panel to :class:`SDMLogic`; the logic converts scene
nodes to ``sdm_logic`` data and back (``SDMLib``) and calls
``sdm_logic.analyze``.  ``sdm_logic`` and its requirements are installed on
first use, after asking, never at import time.
"""

import importlib.util
import logging
import os
import sys
from typing import Annotated, Union

import slicer
import vtk
from slicer import (
    vtkMRMLLabelMapVolumeNode,
    vtkMRMLMarkupsFiducialNode,
    vtkMRMLSegmentationNode,
    vtkMRMLSequenceNode,
)
from slicer.i18n import tr as _
from slicer.i18n import translate
from slicer.parameterNodeWrapper import Choice, WithinRange, parameterNodeWrapper
from slicer.ScriptedLoadableModule import (
    ScriptedLoadableModule,
    ScriptedLoadableModuleLogic,
    ScriptedLoadableModuleTest,
    ScriptedLoadableModuleWidget,
)
from slicer.util import VTKObservationMixin

METHODS = ("l1l2", "l1", "ldm")
"""Motion models: SDM with L1+L2 norms (Eq. 5), SDM with L1 norm (Eq. 4), L2 model (Eq. 3)."""

LONG_AXIS_CINES = 4
"""Long-axis cines the panel takes (e.g. 2-, 3- and 4-chamber views)."""

COMPONENTS = ("Err", "Ecc", "Ell", "Erc", "Erl", "Ecl")
"""Strain components of the output meshes (same names as ``SDMLib.STRAIN_COMPONENTS``)."""

# None is a member: a node parameter starts empty, and the wrapper writes every default on
# construction (a union without None refuses it and the panel cannot open).
LabelsNode = Union[vtkMRMLLabelMapVolumeNode, vtkMRMLSegmentationNode, None]  # noqa: UP007

DOCUMENTATION = "https://github.com/sdm-developers/SDM#use-in-3d-slicer"
"""The README section on the module (also the extension's homepage)."""

PAPER = (
    "Y. Yu, S. Zhang, J. Huang, D. Metaxas and L. Axel, <i>Sparse Deformable Models with "
    "Application to Cardiac Motion Analysis</i>, Information Processing in Medical Imaging "
    "(IPMI 2013), Lecture Notes in Computer Science."
)


#
# SDM
#


class SDM(ScriptedLoadableModule):
    """Module description shown in Slicer's module panel and Help."""

    def __init__(self, parent):
        ScriptedLoadableModule.__init__(self, parent)
        self.parent.title = _("Sparse Deformable Models (SDM)")
        self.parent.categories = [translate("qSlicerAbstractCoreModule", "Cardiac")]
        self.parent.dependencies = ["Sequences", "Segmentations", "Markups", "Plots"]
        self.parent.contributors = ["SDM developers (Sparse Deformable Models project)"]
        self.parent.helpText = _(
            "Measures left-ventricular myocardial strain from grid-tagged cine MRI. Tag "
            "intersections and tag lines are tracked in every plane, a meshless model of the "
            "myocardium is built from the end-diastolic labels and moved with a sparse deformable "
            "model that is robust to tracking outliers, and Green-Lagrange strain is reported in "
            "the cardiac frame (radial, circumferential, longitudinal) per AHA segment.<br>"
            "Select the tagged cine (a volume sequence), its end-diastolic labels and optionally "
            "the RV insertion point and long-axis cines, then click Apply. The strain mesh plays "
            "with the cine in the sequence browser; curves and peak strains are in the plot and "
            "table views. See the <a href=\"{docs}\">documentation</a> for the inputs, the "
            "outputs and a step-by-step example."
        ).format(docs=DOCUMENTATION)
        self.parent.acknowledgementText = _(
            "Implements the method of {paper} The module follows the 3D Slicer scripted-module "
            "conventions."
        ).format(paper=PAPER)
        slicer.app.connect("startupCompleted()", registerSampleData)


def registerSampleData() -> None:
    """Offer the simulated tagged mouse phantom in the Sample Data module (made, not downloaded)."""
    import SampleData

    SampleData.SampleDataLogic.registerCustomSampleDataSource(
        category="Cardiac strain (SDM)", sampleName="SDM tagged mouse phantom",
        thumbnailFileName=os.path.join(os.path.dirname(__file__), "Resources", "Icons", "SDM.png"),
        uris=[], fileNames=[], nodeNames=[],
        customDownloader=lambda source: _loadPhantomWithDisplay(),
    )


def _loadPhantomWithDisplay() -> None:
    with slicer.util.tryWithErrorDisplay(_("Cannot make the SDM phantom."), waitCursor=True):
        logic = SDMLogic()
        if logic.ensureDependencies():
            logic.loadPhantom()
            slicer.util.selectModule("SDM")


class SDMFileReader:
    """Loads an SDM output folder when its ``mesh/frame.pvd`` is dropped or opened."""

    def __init__(self, parent):
        self.parent = parent

    def description(self):
        return _("SDM result")

    def fileType(self):
        return "SDMResult"

    def extensions(self):
        return [_("SDM result") + " (frame.pvd)"]

    def canLoadFile(self, filePath):
        mesh = os.path.dirname(os.path.abspath(filePath))
        return (os.path.basename(filePath) == "frame.pvd" and os.path.basename(mesh) == "mesh"
                and os.path.isfile(os.path.join(mesh, os.pardir, "endo", "endo.pvd")))

    def load(self, properties):
        folder = os.path.dirname(os.path.dirname(os.path.abspath(properties["fileName"])))
        logic = SDMLogic()
        if not logic.ensureDependencies():
            return False
        try:
            outputs = logic.loadResult(folder)
        except Exception as e:  # the reader reports through its return value and the log
            logging.error("SDM: cannot load %s: %s", folder, e)
            return False
        self.parent.loadedNodes = [outputs.mesh_sequence.GetID()]
        return True


#
# SDMParameterNode
#


@parameterNodeWrapper
class SDMParameterNode:
    """State of the SDM panel, saved with the scene.

    cineSequence - short-axis tagged cine (volume sequence), frame 0 = end-diastole.
    labels - ED labels on the cine grid (label map or segmentation).
    rvInsertion - optional anterior RV insertion point (first control point).
    longAxis1..4, longAxis1Labels..longAxis4Labels - optional long-axis cines and their labels.
    method, lam, gamma - motion model, data weight, sparsity threshold in mm (0 = automatic).
    frameInterval - s between frames; 0 = take times from the sequence index.
    neighbors, spacing, groupSparsity - meshless graph size, point spacing in mm (0 = automatic)
        and grouped outliers.
    myocardiumLabel, bloodPoolLabel - label values in the label maps.
    tagSpacing, tagAngles - tag overrides in the words of ``sdm run --tag-spacing/--tag-angles``
        (``"7"``, ``"SA:45,-45 LA1:0,90 LA2:stripe"``); empty = detected per plane.
    component - strain component shown.
    outputMesh - the last result's mesh sequence (the display follows ``component``).
    """

    cineSequence: vtkMRMLSequenceNode
    labels: LabelsNode
    rvInsertion: vtkMRMLMarkupsFiducialNode
    longAxis1: vtkMRMLSequenceNode
    longAxis1Labels: LabelsNode
    longAxis2: vtkMRMLSequenceNode
    longAxis2Labels: LabelsNode
    longAxis3: vtkMRMLSequenceNode
    longAxis3Labels: LabelsNode
    longAxis4: vtkMRMLSequenceNode
    longAxis4Labels: LabelsNode
    method: Annotated[str, Choice(list(METHODS))] = "l1l2"
    lam: Annotated[float, WithinRange(0.01, 100.0)] = 10.0
    gamma: Annotated[float, WithinRange(0.0, 100.0)] = 0.0
    frameInterval: Annotated[float, WithinRange(0.0, 10.0)] = 0.0
    neighbors: Annotated[int, WithinRange(4, 64)] = 12
    spacing: Annotated[float, WithinRange(0.0, 10.0)] = 0.0
    groupSparsity: bool = False
    myocardiumLabel: Annotated[int, WithinRange(1, 255)] = 2
    bloodPoolLabel: Annotated[int, WithinRange(1, 255)] = 3
    tagSpacing: str = ""
    tagAngles: str = ""
    component: Annotated[str, Choice(list(COMPONENTS))] = "Ecc"
    outputMesh: vtkMRMLSequenceNode


#
# SDMWidget
#


class SDMWidget(ScriptedLoadableModuleWidget, VTKObservationMixin):
    """The module panel: wires the .ui to the parameter node and to :class:`SDMLogic`."""

    def __init__(self, parent=None) -> None:
        ScriptedLoadableModuleWidget.__init__(self, parent)
        VTKObservationMixin.__init__(self)
        self.logic = None
        self._parameterNode = None
        self._parameterNodeGuiTag = None
        self._shownComponent = None

    def setup(self) -> None:
        ScriptedLoadableModuleWidget.setup(self)
        uiWidget = slicer.util.loadUI(self.resourcePath("UI/SDM.ui"))
        self.layout.addWidget(uiWidget)
        self.ui = slicer.util.childWidgetVariables(uiWidget)
        uiWidget.setMRMLScene(slicer.mrmlScene)
        self.logic = SDMLogic()
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.StartCloseEvent, self.onSceneStartClose)
        self.addObserver(slicer.mrmlScene, slicer.mrmlScene.EndCloseEvent, self.onSceneEndClose)
        self.ui.applyButton.connect("clicked(bool)", self.onApplyButton)
        self.ui.loadResultButton.connect("clicked(bool)", self.onLoadResultButton)
        self.initializeParameterNode()

    def cleanup(self) -> None:
        self.removeObservers()

    def enter(self) -> None:
        self.initializeParameterNode()

    def exit(self) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._parameterNodeGuiTag = None
            self._unobserveParameterNode()

    def onSceneStartClose(self, caller, event) -> None:
        self.setParameterNode(None)

    def onSceneEndClose(self, caller, event) -> None:
        if self.parent.isEntered:
            self.initializeParameterNode()

    def initializeParameterNode(self) -> None:
        self.setParameterNode(self.logic.getParameterNode())
        if not self._parameterNode.cineSequence:
            first = slicer.mrmlScene.GetFirstNodeByClass("vtkMRMLSequenceNode")
            if (first and first.GetNumberOfDataNodes()
                    and first.GetNthDataNode(0).IsA("vtkMRMLScalarVolumeNode")):
                self._parameterNode.cineSequence = first

    def setParameterNode(self, inputParameterNode) -> None:
        if self._parameterNode:
            self._parameterNode.disconnectGui(self._parameterNodeGuiTag)
            self._unobserveParameterNode()
        self._parameterNode = inputParameterNode
        if self._parameterNode:
            self._parameterNodeGuiTag = self._parameterNode.connectGui(self.ui)
            self.addObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent,
                             self._onParameterNodeModified)
            self._onParameterNodeModified()

    def _unobserveParameterNode(self) -> None:
        self.removeObserver(self._parameterNode, vtk.vtkCommand.ModifiedEvent,
                            self._onParameterNodeModified)

    def _onParameterNodeModified(self, caller=None, event=None) -> None:
        node = self._parameterNode
        ready = bool(node and node.cineSequence and node.labels)
        self.ui.applyButton.enabled = ready
        self.ui.applyButton.toolTip = (
            _("Track the tags, fit the sparse deformable model and compute strain.")
            if ready else _("Select the tagged cine and its end-diastolic labels.")
        )
        if node and node.outputMesh and node.component != self._shownComponent:
            self._shownComponent = node.component
            with slicer.util.tryWithErrorDisplay(_("Cannot show this strain component."),
                                                 waitCursor=True):
                self.logic.showComponent(node.outputMesh, node.component)

    def _shortAxisInput(self):
        """The SA cine, or the list of per-slice SA cines when more slices are checked."""
        first = self._parameterNode.cineSequence
        more = [n for n in self.ui.moreSliceSelector.checkedNodes() if n is not first]
        return [first, *more] if more else first

    def _longAxisInputs(self) -> list:
        """(cine, labels) of each long-axis cine selected (up to 4)."""
        node = self._parameterNode
        pairs = [(getattr(node, f"longAxis{k}"), getattr(node, f"longAxis{k}Labels"))
                 for k in range(1, LONG_AXIS_CINES + 1)]
        return [(cine, labels) for cine, labels in pairs if cine]

    def onLoadResultButton(self) -> None:
        """Rebuild the scene of an ``sdm run``/``sdm demo`` output folder (replacing the Result)."""
        import qt

        folder = qt.QFileDialog.getExistingDirectory(
            slicer.util.mainWindow(), _("Choose an SDM output folder (it holds mesh/frame.pvd)"))
        if not folder:
            return
        with slicer.util.tryWithErrorDisplay(_("Cannot load this SDM result."), waitCursor=True):
            if not self.logic.ensureDependencies():
                return
            node = self._parameterNode
            outputs = self.logic.loadResult(folder, component=node.component,
                                            replace=node.outputMesh)
            self._shownComponent = node.component
            node.outputMesh = outputs.mesh_sequence
            self.ui.statusLabel.text = " ".join(filter(None, [
                _("Loaded {mesh} from {folder}.").format(mesh=outputs.mesh_sequence.GetName(),
                                                         folder=folder),
                self.logic.tagsText(), self.logic.qualityText()]))

    def onApplyButton(self) -> None:
        """Run the analysis with a cancellable progress dialog; errors are shown, not swallowed."""
        with slicer.util.tryWithErrorDisplay(_("SDM analysis failed."), waitCursor=True):
            if not self.logic.ensureDependencies():
                self.ui.statusLabel.text = _("Dependencies not installed: nothing was run.")
                return
            from sdm_logic.errors import CancelledError

            dialog = slicer.util.createProgressDialog(
                windowTitle=_("SDM"), labelText=_("Starting..."), maximum=100
            )
            dialog.setCancelButtonText(_("Cancel"))

            def progress(fraction, message):
                dialog.setValue(int(round(100 * max(0.0, min(1.0, fraction)))))
                dialog.setLabelText(message)
                slicer.app.processEvents()
                return not dialog.wasCanceled

            node = self._parameterNode
            self.ui.statusLabel.text = _("Running...")
            try:
                outputs = self.logic.run(
                    self._shortAxisInput(), node.labels,
                    longAxis=self._longAxisInputs(),
                    rvInsertion=node.rvInsertion,
                    method=node.method, lam=node.lam, gamma=node.gamma or None,
                    frameInterval=node.frameInterval or None, neighbors=node.neighbors,
                    spacing=node.spacing or None, groupSparsity=node.groupSparsity,
                    myocardiumLabel=node.myocardiumLabel, bloodPoolLabel=node.bloodPoolLabel,
                    tagSpacing=node.tagSpacing, tagAngles=node.tagAngles,
                    component=node.component, progress=progress, replace=node.outputMesh,
                )
            except CancelledError:
                self.ui.statusLabel.text = _("Cancelled; no output was added.")
                return
            except Exception:
                self.ui.statusLabel.text = _("Failed; see the error message.")
                raise
            finally:
                dialog.close()
            self._shownComponent = node.component
            node.outputMesh = outputs.mesh_sequence
            self.ui.statusLabel.text = " ".join(filter(None, [
                _("Done: {mesh}, {chart} and {peaks}.").format(
                    mesh=outputs.mesh_sequence.GetName(), chart=outputs.chart.GetName(),
                    peaks=outputs.peaks.GetName()),
                self.logic.tagsText(), self.logic.qualityText()]))


#
# SDMLogic
#


class SDMLogic(ScriptedLoadableModuleLogic):
    """Scene nodes in, scene nodes out; usable from the Python console without the panel.

    Example::

        logic = slicer.util.getModuleLogic("SDM")
        out = logic.run(getNode("cine"), getNode("labels"), method="l1l2", lam=10.0)
    """

    REQUESTER = "SDM"

    def __init__(self) -> None:
        ScriptedLoadableModuleLogic.__init__(self)
        self.lastSummary = {}
        """``summary.json`` content of the last run or loaded folder (``{}`` when unknown)."""

    def getParameterNode(self):
        return SDMParameterNode(super().getParameterNode())

    # -- dependencies ------------------------------------------------------

    @staticmethod
    def requirementsPath() -> str:
        return os.path.join(os.path.dirname(__file__), "Resources", "requirements.txt")

    @classmethod
    def requirements(cls) -> list:
        """Third-party packages sdm_logic needs (``Resources/requirements.txt``)."""
        with open(cls.requirementsPath(), encoding="utf-8") as f:
            lines = [line.strip() for line in f]
        return [line for line in lines if line and not line.startswith("#")]

    @staticmethod
    def sdmLogicSource():
        """Repository root when this module runs from an SDM source checkout, else None."""
        root = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir))
        marker = os.path.join(root, "pyproject.toml")
        if os.path.isfile(marker) and os.path.isdir(os.path.join(root, "sdm_logic")):
            return root
        return None

    @staticmethod
    def _packaging():
        """``slicer.packaging`` (Slicer's pip helpers, Slicer >= 5.12) when present, else None."""
        try:
            import slicer.packaging
        except ImportError:
            return None
        return slicer.packaging

    @classmethod
    def _missing(cls, requirements) -> list:
        packaging = cls._packaging()
        if packaging is not None and hasattr(packaging, "pip_check"):
            return [r for r in requirements if not packaging.pip_check(r)]
        import importlib.metadata
        import re

        missing = []
        for requirement in requirements:
            name = re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0]
            try:
                importlib.metadata.version(name)
            except importlib.metadata.PackageNotFoundError:
                missing.append(requirement)
        return missing

    def _findSdmLogic(self) -> None:
        """Make ``sdm_logic`` importable: bundled with the extension, else a source checkout."""
        if sys.version_info < (3, 10):  # noqa: UP036 - SDM.py loads in older Slicer to say so
            raise RuntimeError(
                f"SDM needs 3D Slicer 5.10 or later (Python >= 3.10); this Slicer runs Python "
                f"{sys.version.split()[0]}. Install a newer Slicer.")
        if importlib.util.find_spec("sdm_logic") is not None:
            return
        source = self.sdmLogicSource()
        if source is None:
            raise RuntimeError(
                "sdm_logic is missing from this SDM installation (it ships next to SDM.py); "
                "reinstall the SDM extension from the Extensions Manager")
        sys.path.insert(0, source)
        importlib.invalidate_caches()

    def ensureDependencies(self, *, ask: bool = True) -> bool:
        """Find sdm_logic and install its missing requirements, after the user agrees.

        ``sdm_logic`` itself ships with the extension (a module loaded from a
        source checkout uses the checkout's copy); only its third-party
        requirements (``Resources/requirements.txt``) may need installing.
        Returns False when the user declines.  Raises when sdm_logic cannot be
        found or installation fails.
        """
        self._findSdmLogic()
        missing = self._missing(self.requirements())
        if not missing:
            return True
        if ask and not slicer.util.confirmOkCancelDisplay(
            _("SDM needs these Python packages, which will now be installed into Slicer's "
              "Python environment:") + "\n\n" + "\n".join(missing),
            windowTitle=_("SDM - Install Python packages"),
        ):
            return False
        packaging = self._packaging()
        if packaging is not None and hasattr(packaging, "pip_ensure"):
            packaging.pip_ensure(missing, prompt_install=False, requester=self.REQUESTER,
                                 skip_in_testing=False)
        else:
            slicer.util.pip_install(list(missing))  # a list: each item is one argument
        importlib.invalidate_caches()
        return True

    # -- analysis ------------------------------------------------------------

    @staticmethod
    def parameters(**values):
        """``SDMParameters`` from keyword values; unknown names raise ParameterError."""
        import dataclasses

        from sdm_logic.errors import ParameterError
        from sdm_logic.pipeline import SDMParameters

        known = {f.name for f in dataclasses.fields(SDMParameters)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(
                f"SDMParameters has no field(s) {unknown}; known: {sorted(known)}")
        return SDMParameters(**values)

    def studyFromNodes(self, cineSequence, labels, *, longAxis=(), rvInsertion=None,
                       frameInterval=None, myocardiumLabel=2, bloodPoolLabel=3):
        """The ``sdm_logic.CineStudy`` the scene nodes describe (LPS, frame 0 = ED)."""
        import SDMLib

        pairs = [item if isinstance(item, (tuple, list)) else (item, None) for item in longAxis]
        return SDMLib.study_from_nodes(
            slicer.mrmlScene, cineSequence, labels, long_axis=pairs, rv_insertion=rvInsertion,
            export=slicer.vtkSlicerSegmentationsModuleLogic.ExportSegmentsToLabelmapNode,
            frame_interval=frameInterval, myocardium_label=myocardiumLabel,
            blood_pool_label=bloodPoolLabel,
        )

    def run(self, cineSequence, labels, *, longAxis=(), rvInsertion=None, method="l1l2", lam=10.0,
            gamma=None, frameInterval=None, neighbors=12, spacing=None, groupSparsity=False,
            myocardiumLabel=2, bloodPoolLabel=3, tagSpacing="", tagAngles="", component="Ecc",
            name=None, progress=None, replace=None):
        """Analyze a tagged cine and add the results to the scene.

        Parameters
        ----------
        cineSequence : vtkMRMLSequenceNode or list of vtkMRMLSequenceNode
            Short-axis tagged cine (scalar volumes), frame 0 = end-diastole, or
            one sequence per SA slice (base to apex; the first indexes the outputs).
        labels : vtkMRMLLabelMapVolumeNode or vtkMRMLSegmentationNode, or a list
            ED myocardium/blood pool on the cine grid (one per per-slice cine,
            or one segmentation for all).
        longAxis : sequence of vtkMRMLSequenceNode or (sequence, labels) pairs
            Optional long-axis cines.
        rvInsertion : vtkMRMLMarkupsFiducialNode, optional
            First control point = anterior RV insertion point.
        method : {"l1l2", "l1", "ldm"}
            Motion model (Eqs. 5, 4, 3 of the paper).
        lam : float
            Data weight lambda.
        gamma : float or None
            Sparsity threshold, mm; None = automatic.
        frameInterval : float or None
            s between frames when the cine index is not a time.
        neighbors : int
            Neighbors per point of the meshless graph.
        spacing : float or None
            Model point spacing, mm; None = chosen from the image resolution.
        groupSparsity : bool
            Group the outliers of a tag intersection.
        tagSpacing, tagAngles : str
            Tag overrides in the words of ``sdm run --tag-spacing/--tag-angles``
            (e.g. ``"SA:45,-45 LA1:0,90 LA2:stripe"``); "" = detected per plane.
        component : str
            Strain component shown first.
        progress : callable, optional
            ``progress(fraction, message) -> bool``; returning False cancels
            (``sdm_logic.errors.CancelledError`` is raised, nothing is added).
        replace : vtkMRMLSequenceNode, optional
            Mesh sequence of an earlier run: its nodes are replaced by the new
            ones (refused before the analysis when it is not an SDM result).

        Returns
        -------
        SDMLib.SDMOutputs
            Mesh/endocardium/epicardium sequences (synchronized with the cine's
            browser) and their displayed proxies, color table, curves table,
            peak-strain table and plot chart.
        """
        import SDMLib

        from sdm_logic.pipeline import analyze
        from sdm_logic.results import viewable

        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if replace is not None:
            SDMLib.linked_outputs(replace)
        study = self.studyFromNodes(
            cineSequence, labels, longAxis=longAxis, rvInsertion=rvInsertion,
            frameInterval=frameInterval, myocardiumLabel=myocardiumLabel,
            bloodPoolLabel=bloodPoolLabel)
        from sdm_logic.tagging import parse_tag_options

        tags = parse_tag_options(tagSpacing.split() or None, tagAngles.split() or None)
        params = self.parameters(method=method, lam=lam, gamma=gamma, neighbors=neighbors,
                                 spacing=spacing, group=groupSparsity, tags=tags)
        logging.info("SDM: analyzing %s (%d planes, %d frames) with %s", study.name,
                     len(study.planes), study.n_frames, params)
        result = analyze(study, params=params, progress=progress)
        self.lastSummary = self._summary(result)
        first = cineSequence[0] if isinstance(cineSequence, (list, tuple)) else cineSequence
        outputs = SDMLib.add_result(
            slicer.mrmlScene, viewable(result), first, name=name or f"SDM {first.GetName()}",
            component=component, sequences_logic=slicer.modules.sequences.logic(),
            replace=replace,
        )
        self._show(outputs)
        return outputs

    def loadResult(self, folder, *, component="Ecc", replace=None):
        """Add an ``sdm run``/``sdm demo`` output folder to the scene, as :meth:`run` does.

        The meshes, surfaces and strain curves are read from ``folder``
        (``mesh/frame.pvd``, ``endo/``, ``epi/``); the sequences play in their
        own browser, indexed by the frame times.

        Returns
        -------
        SDMLib.SDMOutputs
        """
        import SDMLib

        from sdm_logic.loaded import load_result

        if replace is not None:
            SDMLib.linked_outputs(replace)
        result = load_result(folder)
        self.lastSummary = result.summary
        outputs = SDMLib.add_result(
            slicer.mrmlScene, result, None, name=f"SDM {result.name}", component=component,
            sequences_logic=slicer.modules.sequences.logic(), replace=replace)
        self._show(outputs)
        return outputs

    def loadPhantom(self, params=None, *, seed: int = 0):
        """Simulate the tagged phantom and add it to the scene as the module's inputs.

        Parameters
        ----------
        params : sdm_logic.phantom.PhantomParameters, optional
            Default: the built-in mouse phantom.
        seed : int
            Seed of the image noise.

        Returns
        -------
        phantom : sdm_logic.phantom.Phantom
            With the ground-truth motion.
        nodes : SDMLib.StudyNodes
            SA cine and labels, LA cines with their labels, RV insertion point.
        """
        import SDMLib

        from sdm_logic.phantom import PhantomParameters, simulate

        phantom = simulate(params or PhantomParameters(), seed=seed)
        return phantom, SDMLib.study_to_scene(slicer.mrmlScene, phantom.study)

    @staticmethod
    def _summary(result) -> dict:
        """What ``sdm run`` would write to ``summary.json`` for ``result`` ({} if unavailable)."""
        from sdm_logic.results import summary_of

        try:
            return summary_of(result)
        except Exception as e:  # the panel shows less, the analysis itself succeeded
            logging.warning("SDM: no summary of the result: %s", e)
            return {}

    def tagsText(self) -> str:
        """One line on the tags tracked per plane (``lastSummary["tag_geometry"]``), or ""."""
        geometry = self.lastSummary.get("tag_geometry") if isinstance(self.lastSummary, dict) \
            else None
        if not isinstance(geometry, dict) or not geometry:
            return ""
        parts = []
        for name, g in geometry.items():
            try:
                angles = "/".join(f"{a:.0f}" for a in g["angle_deg"])
                spacing = "/".join(f"{v:.3g}" for v in g["spacing_mm"])
                parts.append(f"{name} {g['pattern']} {angles} deg {spacing} mm")
            except (KeyError, TypeError, ValueError):
                continue
        return _("Tags: {planes}").format(planes="; ".join(parts)) if parts else ""

    def qualityText(self) -> str:
        """One line on ``lastSummary["quality"]`` (verdict and reasons), or "" when absent."""
        quality = self.lastSummary.get("quality") if isinstance(self.lastSummary, dict) else None
        if not isinstance(quality, dict) or not isinstance(quality.get("verdict"), str):
            return ""
        reasons = quality.get("reasons")
        reasons = [str(r) for r in reasons] if isinstance(reasons, list) else []
        text = _("Quality: {verdict}").format(verdict=quality["verdict"])
        return text + (" (" + "; ".join(reasons) + ")" if reasons else "")

    @staticmethod
    def _show(outputs) -> None:
        slicer.modules.plots.logic().ShowChartInLayout(outputs.chart)
        sequences = slicer.modules.sequences
        if hasattr(sequences, "toolBar"):
            sequences.toolBar().setActiveBrowserNode(outputs.browser)

    def showComponent(self, meshSequence, component: str) -> None:
        """Color the result of ``meshSequence`` by ``component`` and plot its curves."""
        import SDMLib

        SDMLib.select_component(slicer.mrmlScene, meshSequence, component)


#
# SDMTest
#


class SDMTest(ScriptedLoadableModuleTest):
    """The whole module logic on the built-in phantom (Developer mode: Reload and Test)."""

    def setUp(self):
        slicer.mrmlScene.Clear()

    def runTest(self):
        self.setUp()
        self.test_phantom_end_to_end()
        self.setUp()
        self.test_cancel_adds_nothing()

    def _phantomScene(self):
        logic = SDMLogic()
        self.assertTrue(logic.ensureDependencies(ask=False))
        phantom, nodes = logic.loadPhantom()
        return logic, phantom, nodes.cine, nodes.labels, nodes.long_axis, nodes.rv_insertion

    def test_phantom_end_to_end(self):
        import numpy as np
        import SDMLib
        from vtkmodules.util import numpy_support

        self.delayDisplay("Simulating the tagged phantom")
        logic, phantom, cine, labels, longAxis, rv = self._phantomScene()
        self.delayDisplay("Running SDM")
        out = logic.run(cine, labels, longAxis=longAxis, rvInsertion=rv, method="l1l2")
        frames = phantom.study.n_frames
        self.assertEqual(out.mesh_sequence.GetNumberOfDataNodes(), frames)
        self.assertTrue(out.browser.IsSynchronizedSequenceNode(out.mesh_sequence, True))
        ed = out.mesh_sequence.GetNthDataNode(0).GetMesh()
        for name in ("Displacement", "AHASegment") + COMPONENTS:
            self.assertIsNotNone(ed.GetPointData().GetArray(name), name)
        self.assertEqual(out.mesh.GetDisplayNode().GetActiveScalarName(), "Ecc")
        # the ED mesh, converted back from RAS, lies in the phantom's myocardium (LPS)
        lps = SDMLib.flip_points(numpy_support.vtk_to_numpy(ed.GetPoints().GetData()))
        self.assertGreater(np.mean(phantom.motion.inside_myocardium(lps)), 0.9)
        # global circumferential strain at end-systole agrees with the analytic ground truth
        ecc = numpy_support.vtk_to_numpy(out.curves.GetTable().GetColumnByName("global Ecc"))
        f = int(np.argmin(ecc))
        truth = float(np.mean(phantom.motion.strain(lps, f)[:, 1]))
        self.assertLess(truth, 0.0)
        self.assertLess(abs(ecc[f] - truth), 0.05)
        self.assertEqual(out.chart.GetNumberOfPlotSeriesNodes(), 19)
        self.assertEqual(out.peaks.GetTable().GetNumberOfRows(), 19 * len(COMPONENTS))
        logic.showComponent(out.mesh_sequence, "Err")
        self.assertEqual(out.mesh.GetDisplayNode().GetActiveScalarName(), "Err")
        self.delayDisplay("Test passed")

    def test_cancel_adds_nothing(self):
        from sdm_logic.errors import CancelledError

        logic, _phantom, cine, labels, longAxis, rv = self._phantomScene()
        before = slicer.mrmlScene.GetNumberOfNodes()
        with self.assertRaises(CancelledError):
            logic.run(cine, labels, longAxis=longAxis, rvInsertion=rv,
                      progress=lambda fraction, message: False)
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), before)
        self.delayDisplay("Cancellation test passed")
