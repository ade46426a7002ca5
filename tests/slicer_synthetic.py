"""Test helpers of the Slicer scene tests: the synthetic LV result and MRML node lookups.

The analytic result (:class:`SyntheticResult`) lives with the utility that
renders it, ``SDMExtension/Utilities/synthetic_lv.py``; it is re-exported here.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "SDMExtension" / "Utilities"))

from synthetic_lv import COMPONENTS, SyntheticResult  # noqa: E402, F401


def scene_nodes(scene, cls: str) -> list:
    """All nodes of MRML class ``cls`` in ``scene`` (the collection is released)."""
    collection = scene.GetNodesByClass(cls)
    try:
        return [collection.GetItemAsObject(k) for k in range(collection.GetNumberOfItems())]
    finally:
        collection.UnRegister(None)
