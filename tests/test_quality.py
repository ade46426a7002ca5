"""Quality verdict: the rules on constructed figures, and unreliable studies that are never good."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from sdm_logic.cli import main
from sdm_logic.errors import InputError, ParameterError
from sdm_logic.imageio import PlaneGeometry
from sdm_logic.phantom import PhantomParameters, simulate, write_phantom
from sdm_logic.pipeline import SDMParameters, analyze
from sdm_logic.quality import (
    EXTRAPOLATED,
    PHASE_MATCH,
    QualityThresholds,
    assess,
    explained_losses,
    gross_error_flags,
    sa_coverage,
    slab_myocardium,
)
from sdm_logic.report import write_summary
from sdm_logic.tagging import ControlTracks
from sdm_logic.testing import shuffled_frames, untagged_from

NAMES = ["SA1", "SA2", "LA1"]
F, PER_PLANE = 9, 20


def _clean():
    """All tracks observed, no gross error, tiny residuals: 3 planes of 20 tracks, 9 frames."""
    plane = np.repeat([0, 1, 2], PER_PLANE)
    valid = np.ones((F, plane.size), bool)
    gross = np.zeros_like(valid)
    residual = np.full(valid.shape, 0.003)
    return valid, plane, gross, residual


def _assess(valid, plane, gross, residual, **kwargs):
    opts = {"converged": True, "iterations": 40, "plane_names": NAMES} | kwargs
    return assess(valid, plane, gross, residual, **opts)


def test_clean_study_is_good():
    q = _assess(*_clean())
    assert q.verdict == "good" and q.reasons == [] and q.questionable_frames == []
    assert q.planes == NAMES
    assert np.all(q.lost_fraction == 0) and np.all(q.gross_error_fraction == 0)
    assert np.allclose(q.median_phase_residual, 0.003)


def test_lost_tracks_in_one_plane_make_frames_questionable():
    valid, plane, gross, residual = _clean()
    valid[3:5, PER_PLANE: PER_PLANE + 16] = False  # SA2 loses 16 of 20 tracks in frames 3-4
    valid[6, :10] = False  # SA1 loses 10 of 20 in frame 6: 50 %, not above the limit
    q = _assess(valid, plane, gross, residual)
    assert q.verdict == "questionable"
    assert q.questionable_frames == [3, 4]
    assert q.lost_fraction[3, 1] == pytest.approx(0.8) and q.lost_fraction[6, 0] == 0.5
    assert len(q.reasons) == 1
    assert q.reasons[0] == "SA2: tracks lost above 50 % in frames 3-4 (worst 80 % in frame 3)"
    # the lost tracks are not observed: no gross-error fraction over them
    assert q.gross_error_fraction[3, 1] == 0
    assert q.overall_lost == pytest.approx((32 + 10) / (8 * 60))


def test_gross_errors_count_among_observed_tracks():
    valid, plane, gross, residual = _clean()
    gross[2, 2 * PER_PLANE: 2 * PER_PLANE + 11] = True  # LA1: 11 of 20 flagged in frame 2
    gross[5, 2 * PER_PLANE: 2 * PER_PLANE + 6] = True  # LA1 frame 5: 6 flagged of 10 observed
    valid[5, 2 * PER_PLANE + 10:] = False
    gross[5, 2 * PER_PLANE + 10:] = True  # flags on lost tracks do not count
    q = _assess(valid, plane, gross, residual)
    assert q.gross_error_fraction[2, 2] == pytest.approx(0.55)
    assert q.gross_error_fraction[5, 2] == pytest.approx(0.6)
    assert q.verdict == "questionable" and q.questionable_frames == [2, 5]
    assert any(r.startswith("LA1: observations flagged as gross errors above 50 % in frames 2, 5")
               for r in q.reasons)


def test_large_phase_residual_and_missing_residuals():
    valid, plane, gross, residual = _clean()
    residual[7, :PER_PLANE] = np.r_[np.full(11, 0.2), np.full(9, 0.0)]
    q = _assess(valid, plane, gross, residual)
    assert q.median_phase_residual[7, 0] == pytest.approx(0.2)
    assert q.verdict == "questionable" and q.questionable_frames == [7]
    assert q.reasons == ["SA1: median phase residual above 0.10 rad in frame 7 (worst 0.20 rad "
                         "in frame 7)"]
    q = _assess(valid, plane, gross, None)
    assert q.verdict == "good" and np.all(np.isnan(q.median_phase_residual))


@pytest.mark.parametrize(
    ("change", "phrase"),
    [
        ("converged", "solver did not converge (500 iterations)"),
        ("lost", "of all observations after ED are lost"),
        ("gross", "of the observations after ED are gross errors"),
        ("frames", "5 of the 8 frames after ED are questionable"),
    ],
)
def test_failed_verdicts(change, phrase):
    valid, plane, gross, residual = _clean()
    kwargs = {}
    if change == "converged":
        kwargs = {"converged": False, "iterations": 500}
    elif change == "lost":
        valid[1:, ::3] = valid[1:, 1::3] = False  # two thirds lost everywhere after ED
    elif change == "gross":
        gross[1:, 1::2] = gross[1:, ::3] = True  # two thirds flagged everywhere after ED
    else:
        valid[1:6, :18] = False  # SA1 loses 90 % in 5 of 8 frames; overall 19 % lost
    q = _assess(valid, plane, gross, residual, **kwargs)
    assert q.verdict == "failed"
    assert any(phrase in r for r in q.reasons), q.reasons


def test_four_of_eight_questionable_frames_do_not_fail():
    valid, plane, gross, residual = _clean()
    valid[1:5, :18] = False
    assert _assess(valid, plane, gross, residual).verdict == "questionable"


def test_thresholds_are_adjustable_and_checked():
    valid, plane, gross, residual = _clean()
    valid[4, :8] = False  # 40 % of SA1
    assert _assess(valid, plane, gross, residual).verdict == "good"
    q = _assess(valid, plane, gross, residual, thresholds=QualityThresholds(lost=0.3))
    assert q.verdict == "questionable" and q.questionable_frames == [4]
    for bad in ({"lost": 0.0}, {"gross": 1.0}, {"residual": -1.0}, {"failed_fraction": 2.0}):
        with pytest.raises(ParameterError):
            QualityThresholds(**bad)


def test_bad_shapes_are_input_errors():
    valid, plane, gross, residual = _clean()
    with pytest.raises(InputError, match="residual must be"):
        _assess(valid, plane, gross, residual[:, :5])
    with pytest.raises(InputError, match="valid and gross"):
        _assess(valid, plane, gross[:3], residual)
    with pytest.raises(InputError, match="plane indices"):
        _assess(valid, plane + 1, gross, residual)


def test_to_dict_layout_is_json(tmp_path):
    valid, plane, gross, residual = _clean()
    valid[2, PER_PLANE:] = False  # SA2 has no observed track in frame 2: fraction unknown
    q = _assess(valid, plane, gross, residual)
    path = write_summary(tmp_path / "s.json", {"quality": q.to_dict()})
    d = json.loads(path.read_text())["quality"]
    assert d["verdict"] == "questionable" and d["questionable_frames"] == [2]
    assert d["solver"] == {"converged": True, "iterations": 40}
    assert set(d["per_plane"]) == set(NAMES)
    sa2 = d["per_plane"]["SA2"]
    assert sa2["lost_fraction"][2] == 1.0 and sa2["gross_error_fraction"][2] is None
    assert len(sa2["median_phase_residual_rad"]) == F
    assert d["thresholds"] == {"lost": 0.5, "gross": 0.5, "residual": 0.1,
                               "failed_fraction": 0.5, "extrapolated": 0.5}


def test_gross_error_flags():
    outliers = np.zeros((2, 3, 2))
    outliers[1, 2, 0] = 1e-9
    residuals = np.zeros((2, 3, 2))
    residuals[0, 1, 1] = -0.06  # beyond gamma / 2 = 0.05
    residuals[1, 0, 0] = 0.04
    l1l2 = gross_error_flags(outliers, residuals, "l1l2", 0.1)
    assert l1l2.tolist() == [[False, False, False], [False, False, True]]
    ldm = gross_error_flags(outliers, residuals, "ldm", 0.1)
    assert ldm.tolist() == [[False, True, False], [False, False, False]]


def test_concatenate_keeps_residuals_only_when_every_part_has_them():
    def part(m, residual):
        z = np.zeros((2, m))
        return ControlTracks(np.zeros((m, 3)), np.zeros((2, m, 3)), np.zeros((m, 3, 2)),
                             z > 0, z, np.zeros(m, int), np.zeros(m, int), np.zeros((2, m, 2)),
                             residual=z + residual if residual is not None else None)

    both = ControlTracks.concatenate([part(2, 0.1), part(3, 0.2)])
    assert both.residual.tolist() == [[0.1, 0.1, 0.2, 0.2, 0.2]] * 2
    assert ControlTracks.concatenate([part(2, 0.1), part(3, None)]).residual is None


def test_explained_losses_are_reported_and_not_counted():
    valid, plane, gross, residual = _clean()
    valid[3:5, PER_PLANE: PER_PLANE + 16] = False  # SA2 loses 16 of 20 in frames 3-4
    explained = np.zeros_like(valid)
    explained[3, PER_PLANE: PER_PLANE + 16] = True  # frame 3: all 16 left the slice
    explained[4, PER_PLANE: PER_PLANE + 5] = True  # frame 4: 5 of them; 11 unexplained remain
    explained[6, :3] = True  # not lost: an explanation of an observed track is ignored
    q = _assess(valid, plane, gross, residual, explained=explained)
    assert q.verdict == "questionable" and q.questionable_frames == [4]
    assert q.lost_fraction[3, 1] == pytest.approx(0.8)
    assert q.explained_lost_fraction[3, 1] == pytest.approx(0.8)
    assert q.explained_lost_fraction[4, 1] == pytest.approx(0.25)
    assert q.explained_lost_fraction[6, 0] == 0
    assert q.reasons == [
        "SA2: tracks lost (not explained by through-plane motion) above 50 % in frame 4 "
        "(worst 55 % in frame 4)",
        "SA2: 16 lost tracks in frame 3 explained by through-plane motion out of the slice, "
        "not counted as lost (up to 80 % of the plane's tracks, in frame 3)",
    ]
    assert q.overall_lost == pytest.approx(32 / 480)
    assert q.overall_explained == pytest.approx(21 / 480)
    d = q.to_dict()
    assert d["per_plane"]["SA2"]["explained_lost_fraction"][4] == pytest.approx(0.25)
    assert d["overall"]["explained_lost_fraction"] == pytest.approx(21 / 480)
    # the same loss without explanations: both frames questionable
    assert _assess(valid, plane, gross, residual).questionable_frames == [3, 4]


def test_explained_losses_do_not_fail_a_study():
    valid, plane, gross, residual = _clean()
    valid[1:, ::3] = valid[1:, 1::3] = False  # two thirds lost everywhere after ED ...
    q = _assess(valid, plane, gross, residual, explained=~valid)  # ... all explained
    assert q.verdict == "good" and q.overall_lost == pytest.approx(2 / 3)
    assert len(q.reasons) == 3 and all("explained by through-plane motion" in r for r in q.reasons)
    with pytest.raises(InputError, match="explained must be"):
        _assess(valid, plane, gross, residual, explained=valid[:, :5])


def _crossing_planes():
    """An SA plane z = 0 and an LA plane x = 0, 2 mm thick, 0.25 mm pixels; 6 + 9 tracks."""
    sa = PlaneGeometry(np.zeros(3), np.eye(3), (0.25, 0.2), 2.0)
    la = PlaneGeometry(np.zeros(3), np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
                       (0.25, 0.25), 2.0)
    sa_ed = np.c_[np.linspace(5, 10, 6), np.ones(6), np.zeros(6)]
    la_ed = np.c_[np.zeros(9), np.full(9, 5.0), np.linspace(-4, 4, 9)]  # z -1, 0, 1 in SA's slab
    return [sa, la], np.r_[sa_ed, la_ed], np.r_[np.zeros(6, int), np.ones(9, int)]


def test_explained_losses_need_the_slab_left_and_the_motion_observed():
    geometries, ed, plane = _crossing_planes()
    F, sa, la = 4, plane == 0, plane == 1
    positions = np.repeat(ed[None], F, axis=0)
    # SA material 1.5, 1.2 (beyond the slab by less than a pixel) and 1.3 mm off its plane
    positions[1:, sa, 2] = [[-1.5], [-1.2], [1.3]]
    valid = np.ones((F, len(plane)), bool)
    valid[1:, sa] = False
    valid[1, 0] = True  # observed, although out of the slab: nothing to explain
    gross = np.zeros_like(valid)
    explained = explained_losses(ed, positions, valid, plane, gross, geometries)
    assert explained[:, sa].tolist() == [[False] * 6, [False] + [True] * 5, [False] * 6,
                                         [True] * 6]
    assert not explained[:, la].any()
    # in frame 3 the crossing plane loses 2 of its 3 tracks in SA's slab, or flags them
    two_of_three = np.zeros_like(valid)
    two_of_three[3, np.flatnonzero(la)[3:5]] = True
    for out in (explained_losses(ed, positions, valid & ~two_of_three, plane, gross, geometries),
                explained_losses(ed, positions, valid, plane, two_of_three, geometries)):
        assert out[1].tolist() == explained[1].tolist() and not out[3].any()
    # without the crossing plane (SA-only) nothing is explained
    alone = explained_losses(ed[sa], positions[:, sa], valid[:, sa], plane[sa], gross[:, sa],
                             geometries)
    assert not alone.any()
    with pytest.raises(InputError, match="positions must be"):
        explained_losses(ed, positions[:, :3], valid, plane, gross, geometries)



def _column_below(ed, positions, geometry, base, samples=20000):
    """Independent :func:`slab_myocardium`: the slab column sampled point by point."""
    point, axis = base
    x = positions - np.outer(geometry.distance(positions), geometry.normal)  # onto the plane
    s = ((np.arange(samples) + 0.5) / samples - 0.5) * geometry.thickness
    column = x[:, None, :] + s[None, :, None] * geometry.normal
    carried = point + (positions - ed)[:, None, :]  # the base moves with the material
    return np.mean(np.einsum("nsk,k->ns", column - carried, axis) < 0, axis=1)


def test_slab_myocardium_against_the_sampled_column():
    geometries, ed, plane = _crossing_planes()
    tilt = np.deg2rad(30)  # an SA plane tilted 30 degrees, its normal toward the apex
    sa = PlaneGeometry(np.zeros(3), np.array([[1.0, 0, 0], [0, np.cos(tilt), np.sin(tilt)],
                                              [0, np.sin(tilt), -np.cos(tilt)]]), (0.25, 0.25),
                       2.0)
    base = (np.array([0.0, 0.0, 1.3]), np.array([0.0, 0.0, 1.0]))
    rng = np.random.default_rng(0)
    moved = ed[None] + rng.uniform(-1.5, 1.5, (3, *ed.shape))
    for geometry in (geometries[0], sa):
        phi = slab_myocardium(ed, moved, np.zeros(len(ed), int), [geometry], base)
        for f in range(3):
            want = _column_below(ed, moved[f], geometry, base)
            assert np.abs(phi[f] - want).max() < 1e-3
            assert ((want > 0) & (want < 1)).any() and (want == 1).any()  # partly and wholly
    with pytest.raises(InputError, match="slab_myocardium: need positions"):
        slab_myocardium(ed, moved[0], np.zeros(len(ed), int), [sa], base)


def test_partial_volume_loss_of_a_basal_slab_is_explained():
    """SA slab 2 mm thick (|z| <= 1), base 0.4 mm above its top face; its material descends
    1.2 mm: beyond the face by less than a pixel (0.25 mm), 60 % of the column below the base.
    The loss is explained only where the base entered the slab, the material left it, the
    phase search converged (a contrast loss) and the LA plane observes the motion."""
    geometries, ed, plane = _crossing_planes()
    sa = plane == 0
    positions = np.repeat(ed[None], 5, axis=0)
    positions[1, sa, 2] = -1.2  # the base's exit: out of the slab, the slab 60 % full
    positions[2, sa, 2] = -0.9  # partial volume, the material still in the slab
    positions[3, sa, 2] = 1.2  # the material rose out of the slab: the column stays full
    positions[4, sa, 2] = -1.2
    valid = np.ones((5, len(plane)), bool)
    valid[1:, sa] = False
    residual = np.full(valid.shape, 0.01)
    gross = np.zeros_like(valid)
    gross[4, plane == 1] = True  # frame 4: the crossing plane's observations are gross errors
    near = (np.array([0.0, 0.0, 1.4]), np.array([0.0, 0.0, 1.0]))
    far = (np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, 1.0]))  # a mid slab: refilled
    phi = slab_myocardium(ed, positions, plane, geometries, near)
    assert phi[1, sa] == pytest.approx(0.6) and phi[0, sa] == pytest.approx(1.0)
    explained = explained_losses(ed, positions, valid, plane, gross, geometries, base=near,
                                 residual=residual)
    assert explained[:, sa].all(axis=1).tolist() == [False, True, False, False, False]
    assert not explained[:, ~sa].any()
    for base, res in ((None, residual), (far, residual), (near, None)):
        assert not explained_losses(ed, positions, valid, plane, gross, geometries,
                                    base=base, residual=res).any()
    failed = residual.copy()
    failed[1, np.flatnonzero(sa)[:2]] = np.inf  # two failed phase matches: not contrast losses
    some = explained_losses(ed, positions, valid, plane, gross, geometries, base=near,
                            residual=failed)
    assert some[1, sa].tolist() == [False, False, True, True, True, True]
    alone = explained_losses(ed[sa], positions[:, sa], valid[:, sa], plane[sa], gross[:, sa],
                             geometries, base=near, residual=residual[:, sa])
    assert not alone.any()  # SA-only: nothing explained
    with pytest.raises(InputError, match="residual must be"):
        explained_losses(ed, positions, valid, plane, gross, geometries, base=near,
                         residual=residual[:, :3])


def test_phase_match_is_the_trackers_limit():
    from sdm_logic.tagging import tracking

    assert PHASE_MATCH == tracking._CONVERGED

# -- unreliable studies from a small phantom --------------------------------------------------

SMALL = PhantomParameters(image_size=(72, 72), n_frames=8, n_sa=4, supersampling=1)
FAST = SDMParameters(dense_spacing=None)  # tag points only: the same verdict logic, 3x faster


def _untagged_from(study, start):
    """Tags blurred away from frame ``start`` on (Gaussian of one tag period: tags < 1e-8)."""
    return untagged_from(study, start, SMALL.tag_spacing / SMALL.pixel_spacing)


@pytest.fixture(scope="module")
def small():
    return simulate(SMALL, seed=0)


def test_small_phantom_is_good(small):
    """The control: unchanged, the same study and settings come out good."""
    assert analyze(small.study, FAST).quality.verdict == "good"


def test_shuffled_frames_are_never_good(small):
    q = analyze(shuffled_frames(small.study), FAST).quality
    assert q.verdict != "good"
    assert q.reasons and q.questionable_frames


def test_tags_destroyed_from_mid_systole_fail_and_strict_exits_3(tmp_path, small, capsys):
    """Through the CLI: outputs written, verdict in summary.json and on stderr, exit 3.

    LDM keeps the test fast (SDM-L1+L2 runs into its iteration cap here and fails too:
    ``benchmarks/bench_quality.py``).
    """
    start = max(1, small.es_frame // 2)
    files = write_phantom(replace(small, study=_untagged_from(small.study, start)),
                          tmp_path / "study")
    out = tmp_path / "out"
    argv = ["run", "--sa", files["sa"], "--labels", files["sa_labels"],
            "--la", files["la1"], files["la2"], "--la-labels", files["la1_labels"],
            files["la2_labels"], "--dense-spacing", "none", "--method", "ldm", "--out", out,
            "--strict"]
    assert main([str(a) for a in argv]) == 3
    quality = json.loads((out / "summary.json").read_text())["quality"]
    assert quality["verdict"] == "failed"
    assert set(range(start + 1, SMALL.n_frames)) <= set(quality["questionable_frames"])
    err = capsys.readouterr().err
    assert "sdm run: quality failed" in err
    assert all(reason in err for reason in quality["reasons"])


# SA0 0.2-1.0 mm below the ED base: by end-systole the base has descended through it
BASAL = replace(SMALL, sa_base_offset=0.6)
LDM = replace(FAST, method="ldm")  # the fastest fit; the verdict logic is the same


@pytest.fixture(scope="module")
def basal():
    return simulate(BASAL, seed=0)


def test_basal_slice_left_by_its_material_is_explained_and_good(basal):
    """SA0 loses most of its tracks at end-systole because its myocardium left the slab."""
    res = analyze(basal.study, LDM)
    q = res.quality
    sa0 = q.planes.index("SA0")
    frames = np.flatnonzero(q.explained_lost_fraction[:, sa0] > 0.5)
    assert frames.size and q.lost_fraction[frames, sa0].min() > 0.5  # lost above the limit ...
    assert q.verdict == "good" and q.questionable_frames == []  # ... yet explained: good
    assert any(r.startswith("SA0: ") and "explained by through-plane motion" in r
               for r in q.reasons)
    # the phantom truth agrees: the material of SA0's tracks lies outside its slab then
    geometry = basal.study.planes[0].geometry
    ed = res.tracks.ed_positions[res.used & (res.tracks.plane == 0)]
    for f in frames:
        off = np.abs(geometry.distance(basal.motion.forward(ed, f)))
        assert np.mean(off > geometry.thickness / 2) > 0.95


def test_tags_destroyed_in_the_basal_slice_are_not_explained(basal):
    """The same study with SA0's tags destroyed from frame 1 on, its material still in the slab."""
    study = untagged_from(basal.study, 1, BASAL.tag_spacing / BASAL.pixel_spacing, planes=[0])
    q = analyze(study, LDM).quality
    sa0 = q.planes.index("SA0")
    assert q.lost_fraction[1, sa0] > 0.5 and q.explained_lost_fraction[1, sa0] == 0
    assert q.verdict != "good" and 1 in q.questionable_frames
    assert any(r.startswith("SA0: tracks lost (not explained by through-plane motion) above 50 %")
               for r in q.reasons)


def _stack(heights, thickness=1.0):
    """SA planes normal to z at the given heights, mm."""
    return [PlaneGeometry(origin=(0.0, 0.0, h), direction=np.eye(3), spacing=(0.5, 0.5),
                          thickness=thickness) for h in heights]


def test_sa_coverage_counts_the_model_beyond_the_tracked_slices():
    """Points at heights 0.05..9.95 mm; slabs 1 mm thick at 2, 5 and 8 mm."""
    points = np.c_[np.zeros((100, 2)), np.arange(100) * 0.1 + 0.05]
    sa = _stack([8.0, 2.0, 5.0])  # any order
    c = sa_coverage(points, sa, [True, True, True])
    assert (c.tracked, c.planes) == (3, 3)
    assert c.span == pytest.approx(7.0) and c.extent == pytest.approx(9.9)
    assert c.extrapolated_fraction == pytest.approx(0.30)  # below 1.5 and above 8.5 mm
    only_middle = sa_coverage(points, sa, [False, False, True])
    assert only_middle.extrapolated_fraction == pytest.approx(0.90)
    assert only_middle.span == pytest.approx(1.0) and only_middle.tracked == 1
    assert sa_coverage(points, sa, [False] * 3).extrapolated_fraction == 1.0
    with pytest.raises(InputError, match="one tracked flag per SA plane"):
        sa_coverage(points, sa, [True])


def test_sa_coverage_over_the_limit_is_questionable_with_a_reason():
    points = np.c_[np.zeros((100, 2)), np.arange(100) * 0.1 + 0.05]
    sa = _stack([8.0, 2.0, 5.0])
    covered = _assess(*_clean(), coverage=sa_coverage(points, sa, [True] * 3))
    assert (covered.verdict, covered.reasons) == ("good", [])
    q = _assess(*_clean(), coverage=sa_coverage(points, sa, [False, False, True]))
    assert q.verdict == "questionable" and q.questionable_frames == []
    assert q.reasons == ["SA coverage: 90 % of the model's myocardium lies beyond the 1 tracked "
                         "of 3 SA slices (they span 1 of its 9.9 mm along the stack; limit "
                         "50 %): its in-plane motion there is extrapolated, not observed"]
    d = q.to_dict()["sa_coverage"]
    assert d["extrapolated_fraction"] == pytest.approx(0.9) and d["limit"] == EXTRAPOLATED
    valid, plane, gross, residual = _clean()
    valid[1:, :PER_PLANE] = False  # SA1 lost from frame 1 on: failed stays failed
    assert _assess(valid, plane, gross, residual, coverage=q.coverage).verdict == "failed"



def test_sa_coverage_limit_is_a_threshold():
    """The coverage limit is adjustable and checked like the other thresholds, and
    ``summary.json`` records the one used."""
    points = np.c_[np.zeros((100, 2)), np.arange(100) * 0.1 + 0.05]
    coverage = sa_coverage(points, _stack([8.0, 2.0, 5.0]), [False, False, True])  # 90 % beyond
    lenient = QualityThresholds(extrapolated=0.95)
    q = _assess(*_clean(), coverage=coverage, thresholds=lenient)
    assert (q.verdict, q.reasons) == ("good", [])
    assert q.to_dict()["sa_coverage"]["limit"] == 0.95
    assert q.to_dict()["thresholds"]["extrapolated"] == 0.95
    strict = _assess(*_clean(), coverage=coverage, thresholds=QualityThresholds(extrapolated=0.2))
    assert strict.verdict == "questionable" and "limit 20 %" in strict.reasons[0]
    assert QualityThresholds().extrapolated == EXTRAPOLATED == 0.5
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ParameterError, match="extrapolated"):
            QualityThresholds(extrapolated=bad)

def test_three_slices_one_in_the_heart_are_not_good():
    """3 SA slices 3.3 mm apart, from above the base to below the apex, 2 LA planes.

    Only the middle slice cuts the myocardium; the truth agrees that the study
    cannot give the motion: the ES median error exceeds 8 % of the true motion
    (15.5 % on the full-size benchmark variant) while every frame's figures pass.
    """
    phantom = simulate(replace(SMALL, n_sa=3, sa_spacing=3.3, sa_base_offset=-0.4), seed=0)
    res = analyze(phantom.study, LDM)
    q = res.quality
    assert q.coverage.tracked == 1 and q.coverage.extrapolated_fraction > EXTRAPOLATED
    assert q.verdict == "questionable" and q.questionable_frames == []
    assert q.reasons[0].startswith("SA coverage: ")
    es = phantom.es_frame
    true = phantom.motion.forward(res.model.points, es)
    ok = np.isfinite(true).all(axis=1)
    err = np.linalg.norm(res.positions[es, ok] - true[ok], axis=1)
    assert np.median(err) > 0.08 * np.median(np.linalg.norm(true[ok] - res.model.points[ok],
                                                            axis=1))
