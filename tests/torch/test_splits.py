from __future__ import annotations

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.torch import SplitSpec, assign_splits, load_split, save_split


def table(objects: list[str | None], labels: list[str | None]) -> pd.DataFrame:
    return pd.DataFrame({"episode_id": [f"e{i:03d}" for i in range(len(objects))], "object": objects,
                         "label": labels})


@settings(deadline=None)
@given(st.lists(st.sampled_from(["a", "b", "c", "d", "e", None]), min_size=4, max_size=60), st.integers(0, 99))
def test_object_splits_share_no_object_and_are_reproducible(objects, seed):
    episodes = table(objects, ["stable"] * len(objects))
    spec = SplitSpec(test_fraction=0.3, val_fraction=0.2, seed=seed)
    split = assign_splits(episodes, spec)
    assert split == assign_splits(episodes.sample(frac=1, random_state=seed), spec)  # row order does not matter
    by_split = {s: {o for e, o in zip(episodes["episode_id"], objects) if split[e] == s and o} for s in split.values()}
    names = list(by_split)
    assert all(not (by_split[a] & by_split[b]) for a in names for b in names if a != b)
    assert "train" in split.values()


def test_k_fold_by_object_tests_each_object_once_and_leave_out_one():
    objects = [o for o in "abcdefg" for _ in range(3)]
    episodes = table(objects, ["stable", "unstable", "stable"] * 7)
    tested = []
    for fold in range(3):
        split = assign_splits(episodes, SplitSpec(folds=3, fold=fold, seed=4))
        tested += sorted({o for e, o in zip(episodes["episode_id"], objects) if split[e] == "test"})
    assert sorted(tested) == list("abcdefg")
    split = assign_splits(episodes, SplitSpec(leave_out="c"))
    assert {o for e, o in zip(episodes["episode_id"], objects) if split[e] == "test"} == {"c"}
    with pytest.raises(ValueError, match="leave_out: no object 'z'"):
        assign_splits(episodes, SplitSpec(leave_out="z"))


def test_random_split_is_stratified_by_label():
    labels = ["stable"] * 60 + ["unstable"] * 40
    split = assign_splits(table(["x"] * 100, labels), SplitSpec(by="random", test_fraction=0.2, seed=1))
    test_labels = [lab for (e, s), lab in zip(sorted(split.items()), labels) if s == "test"]
    assert (test_labels.count("stable"), test_labels.count("unstable")) == (12, 8)


def test_a_saved_split_reloads_and_a_foreign_file_is_refused(tmp_path):
    episodes = table(list("aabbcc"), ["stable"] * 6)
    spec = SplitSpec(seed=3)
    path = save_split(tmp_path / "split.json", spec, assign_splits(episodes, spec), stats={"x": 1})
    assert load_split(path) == (spec, assign_splits(episodes, spec), {"stats": {"x": 1}})
    (tmp_path / "bad.json").write_text('{"spec": {"by": "colour"}}')
    with pytest.raises(ValueError, match="bad.json: not a saved split"):
        load_split(tmp_path / "bad.json")
