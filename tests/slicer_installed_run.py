"""SDMLogic.run from an installed-extension layout alone (run as a script by a test).

``python slicer_installed_run.py <scripted-modules folder>`` puts that folder
first on ``sys.path`` (as Slicer does for an installed extension), imports
``SDM.py`` from it over the stand-in application of ``slicer_app_stub``,
analyses a small tagged phantom through the module logic and prints a JSON
summary: where ``SDM``, ``SDMLib`` and ``sdm_logic`` were imported from and
what the run produced.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(layout: Path) -> dict:
    sys.path.insert(0, str(layout))
    from slicer_app_stub import load_sdm, slicer_app

    with slicer_app() as app:
        sdm = load_sdm(layout / "SDM.py")
        logic = sdm.SDMLogic()
        ready = logic.ensureDependencies(ask=False)
        import SDMLib

        import sdm_logic
        from sdm_logic.phantom import PhantomParameters

        small = PhantomParameters(n_frames=2, n_sa=4, image_size=(96, 96), supersampling=1,
                                  slice_samples=1)
        phantom, nodes = logic.loadPhantom(small)
        out = logic.run(nodes.cine, nodes.labels, longAxis=nodes.long_axis,
                        rvInsertion=nodes.rv_insertion, method="ldm")
        table = out.curves.GetTable()
        ecc = table.GetColumnByName("global Ecc")
        return {
            "files": {m.__name__: m.__file__ for m in (sdm, SDMLib, sdm_logic)},
            "ready": ready,
            "source_checkout": logic.sdmLogicSource(),
            "frames": out.mesh_sequence.GetNumberOfDataNodes(),
            "n_frames": phantom.study.n_frames,
            "points": out.mesh_sequence.GetNthDataNode(0).GetMesh().GetNumberOfPoints(),
            "global_ecc": [ecc.GetValue(k) for k in range(ecc.GetNumberOfValues())],
            "charts_shown": [c.GetName() for c in app.charts_shown],
        }


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]))))
