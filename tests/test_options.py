"""Tests of sdm_logic.tagging.options: TrackingOptions validation and plain-data round trip."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sdm_logic.errors import ParameterError
from sdm_logic.imageio import PlaneGeometry
from sdm_logic.pipeline import SDMParameters
from sdm_logic.tagging import TrackingOptions, gabor_bank, track_plane

FORMER_DEFAULTS = {  # the keyword defaults of track_plane before TrackingOptions
    "sigma": 0.5, "n_orientations": 3, "orientation_range": 20.0, "n_spacings": 3,
    "spacing_range": (0.8, 1.35), "masked": True, "mask_erosion": 1.0, "passes": 2,
    "smooth_frames": 1, "tag_lines": True, "dense_sigma": 0.5, "max_motion": None,
    "min_tag_snr": 4.0, "handoff": True,
}

CHANGED = TrackingOptions(sigma=0.7, n_orientations=5, orientation_range=10.0, n_spacings=2,
                          spacing_range=(0.9, 1.2), masked=False, mask_erosion=0.0, passes=1,
                          smooth_frames=0, tag_lines=False, dense_sigma=1.0, max_motion=2.5,
                          min_tag_snr=0.0, handoff=False)


def test_defaults_are_those_of_track_plane_before():
    assert dataclasses.asdict(TrackingOptions()) == FORMER_DEFAULTS
    assert set(FORMER_DEFAULTS) == {f.name for f in dataclasses.fields(TrackingOptions)}
    assert SDMParameters().tracking == TrackingOptions()


def test_every_field_differs_in_the_changed_options():
    for name, value in FORMER_DEFAULTS.items():
        assert getattr(CHANGED, name) != value, name


@pytest.mark.parametrize(
    "field,value",
    [("sigma", 0.05), ("sigma", 2.5), ("sigma", "wide"), ("dense_sigma", 0.1),
     ("n_orientations", 0), ("n_spacings", 2.0), ("passes", 0), ("smooth_frames", -1),
     ("orientation_range", -5.0), ("mask_erosion", np.nan), ("min_tag_snr", -1.0),
     ("max_motion", 0.0), ("max_motion", "far"), ("masked", "yes"), ("tag_lines", 1),
     ("handoff", None), ("spacing_range", (1.2, 0.8)), ("spacing_range", (0.0, 1.0)),
     ("spacing_range", 0.8), ("spacing_range", (0.8, 1.0, 1.2)), ("spacing_range", ("a", 1))],
)
def test_bad_field_is_refused_naming_it(field, value):
    with pytest.raises(ParameterError, match=rf"^TrackingOptions\.{field}") as info:
        TrackingOptions(**{field: value})
    assert "\n" not in str(info.value)


def test_frozen_and_normalized():
    opt = TrackingOptions(spacing_range=[0.9, 1])
    assert opt.spacing_range == (0.9, 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.sigma = 1.0  # type: ignore[misc]
    np.testing.assert_allclose(gabor_bank(np.array([0.9, 0.0]), **CHANGED.bank),
                               gabor_bank(np.array([0.9, 0.0]), n_orientations=5,
                                          orientation_range=10.0, n_spacings=2,
                                          spacing_range=(0.9, 1.2)))


def test_plain_data_round_trip():
    for opt in (TrackingOptions(), CHANGED):
        text = json.dumps(dataclasses.asdict(opt))
        assert TrackingOptions.from_dict(json.loads(text)) == opt
    params = SDMParameters(dense_spacing=None, tracking=CHANGED)
    summary = json.loads(json.dumps(params.to_dict()))
    assert summary["tracking"]["spacing_range"] == [0.9, 1.2]
    again = SDMParameters(dense_spacing=summary["dense_spacing"], tracking=summary["tracking"])
    assert again == params and isinstance(again.tracking, TrackingOptions)
    assert SDMParameters(tracking={"passes": 1}).tracking == TrackingOptions(passes=1)


@pytest.mark.parametrize(
    "values,match",
    [({"sigmaa": 0.5}, r"unknown tracking options \['sigmaa'\]; valid ones: \['sigma', "),
     ({"tag_spacing": 0.7, "tag_angles": (0, 90)}, r"per plane: give tags=TagOptions\("),
     ({"lattice": None}, "per plane"),
     ({"dense_spacing": 0.3}, r"SDMParameters\(dense_spacing=...\)"),
     ({"passes": 0}, r"TrackingOptions\.passes"),
     ("passes=1", "a TrackingOptions or a dict")],
)
def test_from_dict_refuses_unknown_and_misplaced_keys(values, match):
    with pytest.raises(ParameterError, match=match):
        TrackingOptions.from_dict(values)
    with pytest.raises(ParameterError, match=match):
        SDMParameters(tracking=values)


def test_track_plane_takes_only_tracking_options():
    images, mask = np.ones((2, 20, 20)), np.zeros((20, 20), bool)
    mask[5:15, 5:15] = True
    geo = PlaneGeometry(np.zeros(3), np.eye(3), (0.1, 0.1), 1.0)
    with pytest.raises(ParameterError, match="options must be a TrackingOptions"):
        track_plane(images, mask, geo, options={"passes": 1})
    with pytest.raises(ParameterError, match="tags must be a TagOptions"):
        track_plane(images, mask, geo, tags={"SA": None})
    with pytest.raises(TypeError):
        track_plane(images, mask, geo, passes=1)  # the former keywords are gone
