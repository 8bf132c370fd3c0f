"""MomentFeatureDataset and TaxelSequenceDataset, on synthetic hands and the real BioTac SP set."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tactile_data.synth.barrett import synth_barrett_session
from tactile_data.synth.robotiq import synth_robotiq_session
from tactile_data.torch import MomentFeatureDataset, TaxelSequenceDataset, pad_moments, resize_time
from torchtools import converted

pytestmark = pytest.mark.xdist_group("torch/test_features")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def robotiq(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("robotiq"), synth_robotiq_session, 8)


@pytest.fixture(scope="module")
def barrett(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("barrett"), synth_barrett_session, 3)


@settings(deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(1, 6)),
              elements=st.one_of(st.floats(0, 100), st.just(np.nan))))
def test_moments_match_the_sums_of_their_definition(grid):
    m00 = m10 = m01 = 0.0
    for a in range(grid.shape[0]):
        for b in range(grid.shape[1]):
            f = 0.0 if np.isnan(grid[a, b]) else grid[a, b]
            m00, m10, m01 = m00 + f, m10 + a * f, m01 + b * f
    np.testing.assert_allclose(pad_moments(grid, 1), [m00, m10, m01], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(pad_moments(grid, 0), [m00], rtol=1e-12, atol=1e-9)


def test_robotiq_gives_the_papers_17_features_at_the_closing(robotiq):
    raw = MomentFeatureDataset(robotiq, standardize=False, progress=False)
    assert raw.features.shape == (8, 17) and len(raw.feature_names) == 17
    assert raw.feature_names[:3] == ["f1_distal.m00", "f1_distal.m10", "f1_distal.m01"]
    assert raw.feature_names[9:13] == [f"{p}.m00" for p in ("f1_intermediate", "f2_intermediate",
                                                            "f3_intermediate", "palm")]
    episode = raw.dataset.episode(raw.episode_ids[0])
    taxels = episode.stream("taxels")
    at = taxels.loc[taxels["t_ns"] <= episode.meta["closed_ns"], "t_ns"].max()
    cell = taxels[(taxels["t_ns"] == at) & (taxels["pad"] == "f1_distal")].iloc[0]
    grid = np.asarray(cell["values"], float).reshape(cell["rows"], cell["cols"])
    np.testing.assert_allclose(raw.features[0, :3], pad_moments(grid, 1), rtol=1e-5)
    item = raw[0]
    assert item["prototype"] >= 0 and item["object"] and item["label"].dtype == torch.int64


def test_standardisation_uses_the_training_split_only_and_constant_features_stay_zero(robotiq, tmp_path):
    split = {"test_fraction": 0.3, "seed": 1}
    train = MomentFeatureDataset(robotiq, "train", progress=False, **split)
    test = MomentFeatureDataset(robotiq, "test", progress=False, **split)
    raw_test = MomentFeatureDataset(robotiq, "test", standardize=False, progress=False, **split)
    raw_train = MomentFeatureDataset(robotiq, "train", standardize=False, progress=False, **split)
    assert not set(train.objects) & set(test.objects)
    mean, std = raw_train.features.mean(0), raw_train.features.std(0)
    varying = std > 1e-6
    np.testing.assert_allclose(train.features.mean(0)[varying], 0, atol=1e-4)
    np.testing.assert_allclose(test.features[:, varying], ((raw_test.features - mean) / np.where(varying, std, 1))
                               [:, varying], rtol=1e-3, atol=1e-3)
    assert np.isfinite(test.features).all() and (test.features[:, ~varying] == 0).all()
    again = MomentFeatureDataset(robotiq, "test", split_file=train.save_split(tmp_path / "split.json"), progress=False)
    np.testing.assert_array_equal(again.features, test.features)
    X, y, groups = test.to_numpy()
    assert X.shape[0] == len(y) == len(groups) and set(groups) == set(test.objects)


def test_barrett_sequences_have_75_channels_over_the_grasp(barrett):
    ds = TaxelSequenceDataset(barrett, length=40, progress=False)
    assert ds.sequences.shape == (3, 75, 40) and ds.channels[-3:] == [f"bh_j{i}2_joint.effort" for i in (1, 2, 3)]
    assert ds[0]["sequence"].dtype == torch.float32
    with_palm = TaxelSequenceDataset(barrett, length=40, palm=True, window="all", progress=False)
    assert with_palm.sequences.shape == (3, 99, 40)
    moments = MomentFeatureDataset(barrett, standardize=False, progress=False)
    assert moments.features.shape == (3, 3 * 3 + 1 + 4)


@given(arrays(np.float64, st.tuples(st.integers(1, 4), st.integers(2, 30)), elements=st.floats(-1e3, 1e3)),
       st.integers(1, 50))
def test_resize_time_is_linear_interpolation_along_time(values, length):
    out = resize_time(values, length)
    at = np.linspace(0, values.shape[1] - 1, length)
    for channel in range(values.shape[0]):
        np.testing.assert_allclose(out[channel], np.interp(at, np.arange(values.shape[1]), values[channel]),
                                   atol=1e-9)


@pytest.mark.long
@pytest.mark.xdist_group("biotac")  # one worker converts the set for both
def test_the_real_biotac_set_gives_1276_finite_rows_in_41_groups(biotac):
    out, _ = biotac
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing left out
        ds = MomentFeatureDataset(out, progress=False)
    X, y, groups = ds.to_numpy()
    assert X.shape == (1276, 9) and np.isfinite(X).all() and len(set(groups)) == 41
    assert (X[:, 1] == 0).all()  # m10 of a 1 x 24 pad: one row, a constant 0 kept at 0
    assert sorted(np.unique(y)) == [0, 1]


def test_the_feature_cache_follows_the_episodes_table_and_standardising_needs_a_training_split(robotiq, tmp_path):
    import json
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "out"
    shutil.copytree(robotiq, root)
    before = MomentFeatureDataset(root, standardize=False, progress=False).features[0]
    table = pq.read_table(root / "dataset" / "episodes.parquet")
    metas = [json.loads(m) for m in table["meta_json"].to_pylist()]
    metas[0]["closed_ns"] += 1_500_000_000  # the hand closed later
    index = table.schema.get_field_index("meta_json")
    table = table.set_column(index, table.schema.field(index), pa.array([json.dumps(m) for m in metas]))
    pq.write_table(table, root / "dataset" / "episodes.parquet")
    after = MomentFeatureDataset(root, standardize=False, progress=False).features[0]
    assert not np.array_equal(before, after)
    objects = sorted(set(MomentFeatureDataset(root, progress=False).objects))
    with pytest.raises(ValueError, match="no training episodes to standardise with"):
        MomentFeatureDataset(root, "test", split_file=_all_test_split(root, tmp_path), progress=False)
    with pytest.raises(ValueError, match="leave_out needs split_by='object' and no folds"):
        MomentFeatureDataset(root, leave_out=objects[0], folds=2, progress=False)


def _all_test_split(root, tmp_path):
    """A saved split that puts every episode in test."""
    from tactile_data.torch import SplitSpec, save_split

    ids = MomentFeatureDataset(root, standardize=False, progress=False).episode_ids
    return save_split(tmp_path / "all-test.json", SplitSpec(), {e: "test" for e in ids})


@pytest.mark.parametrize("bad", [np.inf, -np.inf])
def test_non_finite_taxels_leave_their_episode_out_with_one_warning_naming_it(robotiq, tmp_path, bad):
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "out"
    shutil.copytree(robotiq, root)
    path = root / "dataset" / "taxels" / "trial_001.parquet"
    table = pq.read_table(path)
    values = [[bad, *cells[1:]] for cells in table["values"].to_pylist()]  # one cell of every pad, every sample
    index = table.schema.get_field_index("values")
    pq.write_table(table.set_column(index, table.schema.field(index), pa.array(values, table.schema.field(index).type)),
                   path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        moments = MomentFeatureDataset(root, standardize=False, progress=False)
        sequences = TaxelSequenceDataset(root, window="all", length=8, progress=False)
    assert [str(w.message) for w in caught] == [
        f"{name}: 1 episodes left out: 1 with non-finite taxel values (trial_001)"
        for name in ("MomentFeatureDataset", "TaxelSequenceDataset")]  # no numpy RuntimeWarning
    assert "trial_001" not in moments.episode_ids and len(moments) == 7 and np.isfinite(moments.features).all()
    assert "trial_001" not in sequences.episode_ids and np.isfinite(sequences.sequences).all()
