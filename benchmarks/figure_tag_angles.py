"""Figure of ``docs/tagging.md``: the ``--tag-angles`` convention on real phantom images.

Two ED planes of the phantom (an SA grid at 20/110 degrees, LA stripes), each
with the tag sets detected by :func:`sdm_logic.tagging.detect_lattice` drawn as
arrows along the tag normals from the image ``i`` axis toward ``j``.

Run: ``python benchmarks/figure_tag_angles.py [OUT.png]`` (default
``docs/images/tag_angles.png``).
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sdm_logic.phantom import PhantomParameters, simulate  # noqa: E402
from sdm_logic.tagging import plane_lattice  # noqa: E402


def main(out: str = "docs/images/tag_angles.png") -> None:
    params = PhantomParameters(n_frames=2, tag_model="spamm", sa_tag_angle_deg=20.0,
                               la_tags="stripe", n_sa=4)
    study = simulate(params, seed=0).study
    planes = [study.planes[1], study.la_planes[0]]
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.6))
    for ax, plane in zip(axes, planes, strict=True):
        mask = plane.labels == study.myocardium_label
        lat = plane_lattice(plane.images[0], mask, plane.geometry, name=plane.name)
        desc = lat.describe(plane.geometry.spacing, plane.geometry.basis)
        ax.imshow(plane.images[0], cmap="gray", origin="upper")
        c = np.array(plane.images[0].shape[::-1]) / 2
        for n, angle in enumerate(desc["angle_deg"]):
            a = np.deg2rad(angle)
            d = 28 * np.array([np.cos(a), np.sin(a)])  # i right, j down: imshow's axes
            ax.annotate("", xy=c + d, xytext=c, arrowprops={"color": "C1", "width": 2})
            ax.text(*(c + 1.15 * d), f"{angle:.1f}°", color="C1", fontsize=11,
                    ha="center", va="center", weight="bold")
            if n == 0:
                ax.annotate("", xy=c + [34, 0], xytext=c,
                            arrowprops={"color": "C0", "width": 1, "linestyle": "--"})
        ax.set_title(f"{plane.name}: {desc['pattern']} "
                     f"{'/'.join(f'{s:.2f}' for s in desc['spacing_mm'])} mm", fontsize=11)
        ax.set_xlabel("i (columns) →")
        ax.set_ylabel("j (rows) →, downward")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("--tag-angles: tag normals in degrees from the image i axis toward j",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
