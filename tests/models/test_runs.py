"""`tactile-data train|eval`: model folders, reports, resumption and the errors of each."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tactile_data.cli import main
from tactile_data.models.metrics import classification_metrics
from tactile_data.models.report import to_json
from tactile_data.models.robustness import CONDITIONS
from tactile_data.models.runs import ModelError, Settings, _load_klr, _load_network, evaluate_models, train_model
from tactile_data.models.training import TrainConfig, predict
from tactile_data.synth.barrett import synth_barrett_session
from tactile_data.synth.robotiq import synth_robotiq_session
from tactile_data.torch import MomentFeatureDataset, TripletDataset
from torchtools import coded_episode, converted, write_dataset

TINY = Settings(epochs=1, size=16)


@pytest.fixture(scope="module")
def exo(tmp_path_factory):
    """Ten coded-frame episodes of five objects, one stable and one unstable each."""
    out = tmp_path_factory.mktemp("exo")
    rows = [coded_episode(out, f"ep{i}", fps=30, frames=100, label=("stable", "unstable")[i % 2], obj=f"obj{i // 2}")
            for i in range(10)]
    return write_dataset(out, rows)


def test_ndconv_trains_resumes_and_its_report_holds_the_models_own_predictions(exo, tmp_path):
    model_dir, ablation = tmp_path / "ndconv", tmp_path / "ablation"
    first = train_model("ndconv", exo, model_dir, TINY, progress=False)
    assert first["status"] == "trained" and len(first["result"]["losses"]) == 1
    resumed = train_model("ndconv", exo, model_dir, Settings(epochs=2, size=16), progress=False)
    assert resumed["result"]["losses"][:1] == first["result"]["losses"] and len(resumed["result"]["losses"]) == 2
    train_model("ndconv", exo, ablation, Settings(epochs=1, size=16, preset="small-no-ndconv"), progress=False)
    written = evaluate_models("ndconv", exo, [model_dir, ablation], tmp_path / "report", progress=False)
    assert sorted(p.name for p in written) == ["metrics.json", "report.md", "robustness.png", "training_loss.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written if p.suffix == ".png")
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert set(metrics["models"]) == {"ndconv (small)", "ablation (small-no-ndconv)"}
    entry = metrics["models"]["ndconv (small)"]
    assert set(entry["conditions"]) == set(CONDITIONS)
    info = json.loads((model_dir / "model.json").read_text())
    test = TripletDataset(exo, "test", size=16, split_file=model_dir / "split.json", progress=False)
    labels, stable = predict(_load_network("ndconv", model_dir, info), test, config=TrainConfig(device="cpu"))
    assert entry["test_episodes"] == len(test) == 2
    assert entry["conditions"]["clean"] == classification_metrics(labels, stable > 0.5)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| ndconv (small) | object | 2 |" in report and "alpha=0.4" in report and "beta=0.08" in report


def test_reports_are_strict_json_where_a_number_is_not_finite():
    assert json.loads(to_json({"loss": [0.5, float("nan")], "f1": float("inf"), "n": 3})) == {
        "loss": [0.5, None], "f1": None, "n": 3}


def test_models_of_one_folder_name_keep_their_own_results(exo, tmp_path):
    first, second = tmp_path / "a" / "model", tmp_path / "b" / "model"
    for folder, seed in ((first, 0), (second, 1)):
        train_model("ndconv", exo, folder, Settings(epochs=1, size=16, seed=seed), progress=False)
    evaluate_models("ndconv", exo, [first, second], tmp_path / "report", progress=False)
    models = json.loads((tmp_path / "report" / "metrics.json").read_text())["models"]
    assert set(models) == {f"{first} (small)", f"{second} (small)"}
    assert [models[name]["model"] for name in sorted(models)] == [str(first), str(second)]
    with pytest.raises(ModelError, match="given twice"):
        evaluate_models("ndconv", exo, [first, tmp_path / "a" / ".." / "a" / "model"], tmp_path / "r2", progress=False)


def test_a_folder_of_another_model_or_an_unfinished_one_is_refused(exo, tmp_path):
    model_dir = tmp_path / "m"
    train_model("ndconv", exo, model_dir, TINY, progress=False)
    with pytest.raises(ModelError, match="holds another model"):
        train_model("ndconv", exo, model_dir, Settings(epochs=1, size=32), progress=False)
    with pytest.raises(ModelError, match="a ndconv model, not sequence"):
        evaluate_models("sequence", exo, [model_dir], tmp_path / "r")
    info = json.loads((model_dir / "model.json").read_text())
    (model_dir / "model.json").write_text(json.dumps({**info, "status": "training"}))
    with pytest.raises(ModelError, match="training did not finish"):
        evaluate_models("ndconv", exo, [model_dir], tmp_path / "r")
    with pytest.raises(ModelError, match="not a model folder"):
        evaluate_models("ndconv", exo, [tmp_path], tmp_path / "r")
    assert not (tmp_path / "r").exists()  # nothing written for a refused evaluation
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        train_model("ndconv", exo, tmp_path / "fresh", Settings(epochs=1, size=16, preset="huge"))
    assert not (tmp_path / "fresh").exists()


@pytest.mark.parametrize("damage", [b"", b"\x80garbage" * 50])
def test_damaged_weights_are_one_line_errors_for_eval_and_for_resuming(exo, tmp_path, capsys, damage):
    model_dir = tmp_path / "m"
    train_model("ndconv", exo, model_dir, TINY, progress=False)
    (model_dir / "checkpoint.pt").write_bytes(damage)
    assert main(["eval", "ndconv", str(exo), "--model", str(model_dir), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert main(["train", "ndconv", str(exo), "--out", str(model_dir), "--size", "16", "--epochs", "2",
                 "--quiet"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("warning: ")]  # torch's
    assert len(err) == 2 and err[0].startswith(f"error: {model_dir / 'checkpoint.pt'}: unreadable")
    assert err[1].startswith(f"error: {model_dir / 'checkpoint.pt'}: cannot resume from it")
    assert not (tmp_path / "r").exists() and not list(model_dir.glob(".~*"))


def test_the_cli_errors_are_one_line_with_exit_2(exo, tmp_path, capsys):
    assert main(["eval", "ndconv", str(exo), "--model", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert main(["train", "klr", str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"error: {tmp_path}: not a model folder (no model.json)",
                   f"error: {tmp_path}: not a converted dataset (no episodes.parquet in it or in its dataset/)"]


@pytest.fixture(scope="module")
def robotiq(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("robotiq"), synth_robotiq_session, 24)


def test_klr_is_chosen_by_cross_validation_saved_and_restored_exactly(robotiq, tmp_path, capsys):
    assert main(["train", "klr", str(robotiq), "--out", str(tmp_path / "klr"), "--quiet"]) == 0
    assert "trained klr on" in capsys.readouterr().out
    info = json.loads((tmp_path / "klr" / "model.json").read_text())
    restored = _load_klr(tmp_path / "klr", info)
    test = MomentFeatureDataset(robotiq, "test", split_file=tmp_path / "klr" / "split.json", progress=False)
    X, y, _ = test.to_numpy()
    train = MomentFeatureDataset(robotiq, "train", split_file=tmp_path / "klr" / "split.json", progress=False)
    refit = restored.__class__(c=info["result"]["c"], sigma=info["result"]["sigma"])
    refit.fit(*train.to_numpy()[:2], train.prototypes)
    assert np.array_equal(restored.predict(X, test.prototypes), refit.predict(X, test.prototypes))
    assert main(["eval", "klr", str(robotiq), "--model", str(tmp_path / "klr"), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    damaged = tmp_path / "damaged"
    shutil.copytree(tmp_path / "klr", damaged)
    (damaged / "klr.npz").write_bytes((damaged / "klr.npz").read_bytes()[:100])
    assert main(["eval", "klr", str(robotiq), "--model", str(damaged), "--out", str(tmp_path / "r2"), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith(f"error: {damaged / 'klr.npz'}: unreadable")
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["overall"]["per-prototype"] == classification_metrics(y, restored.predict(X, test.prototypes))
    assert len(metrics["elimination"]["removed"]) == X.shape[1] == 17
    assert {p.name for p in (tmp_path / "r").iterdir()} >= {"elimination.png", "mds.png", "report.md"}


def test_the_sequence_network_trains_and_evaluates_on_barrett(tmp_path):
    root = converted(tmp_path, synth_barrett_session, 5)
    assert main(["train", "sequence", str(root), "--out", str(tmp_path / "seq"), "--epochs", "2",
                 "--split-by", "random", "--quiet"]) == 0
    info = json.loads((tmp_path / "seq" / "model.json").read_text())
    assert info["result"]["architecture"] == {"channels": 75, "strains": 3}
    assert main(["eval", "sequence", str(root), "--model", str(tmp_path / "seq"), "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["models"]["seq"]["split"] == "random"
    assert metrics["models"]["seq"]["test_episodes"] == 5 - info["result"]["train_episodes"] > 0
    # another hand's sequences (another channel layout) are refused, not fed to the model
    other = tmp_path / "robotiq"
    other.mkdir()
    robotiq = converted(other, synth_robotiq_session, 5)  # trial_000 ... trial_004: the split's episode ids
    with pytest.raises(ValueError, match="trained on 75"):
        evaluate_models("sequence", robotiq, [tmp_path / "seq"], tmp_path / "r2", progress=False)
