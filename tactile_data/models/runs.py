"""Training and evaluating the bundled models on a converted dataset, as ``tactile-data train`` and
``tactile-data eval`` do.

A model folder holds ``model.json`` (the kind, the settings, the dataset and the training's
result; ``"status": "trained"`` once complete), ``split.json`` (the split, with the feature
statistics of the training split) and the weights: ``checkpoint.pt`` (state dicts, read with
``weights_only=True``) for the networks, ``klr.npz`` for the kernel logistic regression. Training
a network again into the same folder with the same settings resumes it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tactile_data.atomic import atomic_path
from tactile_data.lock import output_lock
from tactile_data.models.klr import KernelLogisticRegression, PrototypeKLR
from tactile_data.models.klr_analysis import backward_elimination, loo_object_cv, mds
from tactile_data.models.metrics import classification_metrics
from tactile_data.models.ndconv_net import PRESETS, NDConvNet
from tactile_data.models.report import Report, markdown_table, to_json
from tactile_data.models.robustness import robustness
from tactile_data.models.sequence_net import TaxelSequenceNet
from tactile_data.models.training import CHECKPOINT, TrainConfig, predict, train
from tactile_data.torch import MomentFeatureDataset, TaxelSequenceDataset, TripletDataset
from tactile_data.torch.splits import Split

__all__ = ["KINDS", "ModelError", "Settings", "evaluate_models", "train_model"]

MODEL_FILE, SPLIT_FILE, KLR_FILE = "model.json", "split.json", "klr.npz"
FORMAT = 1
# The (c, sigma) grid of the KLR's leave-one-object-out selection; sigma in units of the feature
# count, the mean squared distance of standardised features being twice that.
KLR_CS = (1e-3, 1e-2, 1e-1, 1.0)
KLR_SIGMAS = (0.0625, 0.25, 1.0, 4.0, 16.0)
ELIMINATION_FOLDS = 5  # backward elimination cross-validates over objects in this many folds (d^2 / 2 of them)


class ModelError(ValueError):
    """A model folder that cannot be used (the message names it)."""


@dataclass(frozen=True)
class Settings:
    """How a model is trained (``None``: the kind's default).

    Attributes:
        epochs: Training epochs (networks; default 30, as the paper).
        preset: NDConvNet preset (default ``small``).
        seed: Seeds the split, the initial weights and the batches.
        size: Frame side for NDConvNet (default 256).
        length: Sequence length for TaxelSequenceNet (default 64).
        split_by: ``"object"`` (unseen objects in the test split) or ``"random"``.
        test_fraction: Share of the episodes (objects) held out for testing.
        lr: Adam's learning rate (default: the kind's; ndconv 1e-4, as the paper).
        adam_eps: Adam's epsilon (default: the kind's; ndconv 1e-3, as the paper).
    """

    epochs: int | None = None
    preset: str | None = None
    seed: int = 0
    size: int | None = None
    length: int | None = None
    split_by: str = "object"
    test_fraction: float = 0.2
    lr: float | None = None
    adam_eps: float | None = None

    def split_args(self) -> dict[str, Any]:
        return {"split_by": self.split_by, "test_fraction": self.test_fraction, "seed": self.seed}


def _write_json(path: Path, value: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(to_json(value), encoding="utf-8")


def _read_model(folder: Path, kind: str) -> dict[str, Any]:
    try:
        info = json.loads((folder / MODEL_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"{folder}: not a model folder (no {MODEL_FILE})") from None
    except (OSError, ValueError) as error:
        raise ModelError(f"{folder / MODEL_FILE}: unreadable ({error})") from None
    if not isinstance(info, dict) or info.get("format") != FORMAT or info.get("kind") not in KINDS:
        raise ModelError(f"{folder / MODEL_FILE}: not a tactile-data model")
    if info["kind"] != kind:
        raise ModelError(f"{folder}: a {info['kind']} model, not {kind}")
    if info.get("status") != "trained":
        raise ModelError(f"{folder}: training did not finish (train again into it to resume)")
    try:
        Settings(**info["settings"])
        if not isinstance(info["result"], dict):
            raise TypeError("result is not an object")
    except (KeyError, TypeError) as error:
        raise ModelError(f"{folder / MODEL_FILE}: not a tactile-data model ({error})") from None
    return info


def _config(settings: Settings, **defaults: Any) -> TrainConfig:
    config = replace(TrainConfig(seed=settings.seed), **defaults)
    if settings.epochs is not None:
        config = replace(config, epochs=settings.epochs)
    if settings.lr is not None:
        config = replace(config, lr=settings.lr)
    return replace(config, eps=settings.adam_eps) if settings.adam_eps is not None else config


# --- the networks ------------------------------------------------------------------------------

def _ndconv_data(root: Path, split: Split, settings: Settings, progress: bool, **split_args: Any) -> TripletDataset:
    return TripletDataset(root, split, size=settings.size or 256, random_t=split == "train", progress=progress,
                          **split_args)


def _sequence_data(root: Path, split: Split, settings: Settings, progress: bool,
                   **split_args: Any) -> TaxelSequenceDataset:
    return TaxelSequenceDataset(root, split, length=settings.length or 64, progress=progress, **split_args)


def _architecture(kind: str, dataset: Any) -> dict[str, Any]:
    if kind == "sequence":
        strains = sum(name.endswith(".effort") for name in dataset.channels)
        return {"channels": len(dataset.channels), "strains": strains}
    return {}


def _network(kind: str, settings: Settings, architecture: dict[str, Any]) -> torch.nn.Module:
    if kind == "ndconv":
        return NDConvNet(settings.preset or "small", settings.size or 256)
    return TaxelSequenceNet(**architecture)


@dataclass(frozen=True)
class _Network:
    """What differs between the two networks' runs."""

    key: str
    data: Callable[..., Any]
    defaults: dict[str, Any]  # TrainConfig fields


NETWORKS = {
    "ndconv": _Network("triplets", _ndconv_data, {}),  # the paper's optimiser settings
    "sequence": _Network("sequence", _sequence_data, {"lr": 1e-3, "eps": 1e-8}),  # Adam's defaults
}


def _resolved(kind: str, settings: Settings) -> Settings:
    if kind == "ndconv":
        if settings.preset is not None and settings.preset not in PRESETS:
            raise ValueError(f"unknown preset {settings.preset!r} (presets: {', '.join(PRESETS)})")
        return replace(settings, preset=settings.preset or "small", size=settings.size or 256)
    if kind == "sequence":
        if settings.length is not None and settings.length < 4:
            raise ValueError(f"the sequence length must be at least 4 (the network pools in time), "
                             f"not {settings.length}")
        return replace(settings, length=settings.length or 64)
    return settings


def _train_network(kind: str, root: Path, out: Path, settings: Settings,
                   progress: bool) -> tuple[dict[str, Any], Any]:
    spec = NETWORKS[kind]
    dataset = spec.data(root, "train", settings, progress, **settings.split_args())
    if not len(dataset):
        raise ValueError(f"{root}: no labelled training episodes for {kind} ({dataset.spec})")
    architecture = _architecture(kind, dataset)
    torch.manual_seed(settings.seed)  # the initial weights
    model = _network(kind, settings, architecture)
    config = _config(settings, **spec.defaults)
    losses = train(model, dataset, out, key=spec.key, config=config, progress=progress)
    return {"architecture": architecture, "losses": losses, "train_episodes": len(dataset),
            "parameters": sum(p.numel() for p in model.parameters()), "optimiser": asdict(config),
            **({"channels": dataset.channels} if kind == "sequence" else {})}, dataset


def _load_network(kind: str, folder: Path, info: dict[str, Any]) -> torch.nn.Module:
    model = _network(kind, Settings(**info["settings"]), info["result"]["architecture"])
    try:
        state = torch.load(folder / CHECKPOINT, weights_only=True, map_location="cpu")
        model.load_state_dict(state["model"])
    except Exception as error:  # noqa: BLE001 - any unreadable or foreign file: one line
        first = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise ModelError(f"{folder / CHECKPOINT}: unreadable, or not this model's weights "
                         f"({type(error).__name__}: {first})") from None
    return model


# --- the kernel logistic regression ------------------------------------------------------------

def _train_klr(root: Path, out: Path, settings: Settings, progress: bool) -> tuple[dict[str, Any], Any]:
    dataset = MomentFeatureDataset(root, "train", progress=progress, **settings.split_args())
    X, y, groups = dataset.to_numpy()
    if len(np.unique(y)) < 2:
        raise ValueError(f"{root}: the training split needs stable and unstable grasps, it has {len(y)} of one")
    d = X.shape[1]
    search = loo_object_cv(X, y, groups, KLR_CS, [s * d for s in KLR_SIGMAS])
    model = PrototypeKLR(c=search.c, sigma=search.sigma).fit(X, y, dataset.prototypes)
    arrays = _klr_arrays(model)
    with atomic_path(out / KLR_FILE) as tmp, open(tmp, "wb") as file:
        np.savez(file, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle
    return {"c": search.c, "sigma": search.sigma, "cv_accuracy": search.best_accuracy,
            "train_episodes": len(y), "features": dataset.feature_names}, dataset


def _klr_arrays(model: PrototypeKLR) -> dict[str, np.ndarray]:
    """The fitted models as arrays: ``<model>/<attribute>``, ``shapeless`` and ``prototype=<p>``."""
    models: dict[str, Any] = {"shapeless": model.shapeless_,
                              **{f"prototype={p}": m for p, m in model.models_.items()}}
    arrays = {}
    for name, fitted in models.items():
        if isinstance(fitted, KernelLogisticRegression):
            arrays.update({f"{name}/{k}": np.asarray(v) for k, v in vars(fitted).items() if k.endswith("_")})
        else:  # a prototype whose grasps were all of one class
            arrays[f"{name}/constant"] = np.asarray(fitted)
    return arrays


def _load_klr(folder: Path, info: dict[str, Any]) -> PrototypeKLR:
    result = info["result"]
    model = PrototypeKLR(c=result["c"], sigma=result["sigma"])
    model.models_ = {}
    try:
        with np.load(folder / KLR_FILE, allow_pickle=False) as arrays:
            fitted: dict[str, dict[str, np.ndarray]] = {}
            for key in arrays.files:
                name, _, attribute = key.partition("/")
                fitted.setdefault(name, {})[attribute] = arrays[key]
    except Exception as error:  # noqa: BLE001 - truncated, bad CRC, not an npz: one line
        first = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise ModelError(f"{folder / KLR_FILE}: unreadable ({type(error).__name__}: {first})") from None
    if "shapeless" not in fitted or not all({"X_fit_", "dual_coef_", "intercept_", "classes_"} <= set(a)
                                            for a in fitted.values() if "constant" not in a):
        raise ModelError(f"{folder / KLR_FILE}: not a fitted kernel logistic regression")
    for name, attributes in fitted.items():
        if "constant" in attributes:
            restored: Any = attributes["constant"].item()
        else:
            restored = KernelLogisticRegression(c=result["c"], sigma=result["sigma"])
            for attribute, value in attributes.items():
                setattr(restored, attribute, value if value.ndim else value.item())
        if name == "shapeless":
            model.shapeless_ = restored
        else:
            model.models_[int(name.removeprefix("prototype="))] = restored
    return model


# --- training ----------------------------------------------------------------------------------

KINDS = ("ndconv", "klr", "sequence")


def train_model(kind: str, root: str | Path, out: str | Path, settings: Settings = Settings(), *,
                progress: bool = True) -> dict[str, Any]:
    """Trains a bundled model on the training split of the dataset at ``root`` into the folder
    ``out``; returns what ``model.json`` holds.

    Raises:
        ModelError: ``out`` holds another model, or is in use by another run.
        ValueError: The dataset has no usable training episodes.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown model {kind!r} (models: {', '.join(KINDS)})")
    root, out, settings = Path(root), Path(out), _resolved(kind, settings)
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        wanted = asdict(settings)
        info: dict[str, Any] = {"format": FORMAT, "kind": kind, "settings": wanted, "dataset": str(root.resolve()),
                                "status": "training"}
        if (out / MODEL_FILE).exists() and any((out / name).exists() for name in (CHECKPOINT, KLR_FILE)):
            try:
                before = json.loads((out / MODEL_FILE).read_text(encoding="utf-8"))
                held = (before["kind"], {k: v for k, v in before["settings"].items() if k != "epochs"},
                        before["dataset"])
            except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
                raise ModelError(f"{out / MODEL_FILE}: unreadable ({error}); train into another folder") from None
            if held != (kind, {k: v for k, v in wanted.items() if k != "epochs"}, info["dataset"]):
                raise ModelError(f"{out}: holds another model ({held[0]} on {held[2]}, {held[1]}); "
                                 "train into another folder")
        _write_json(out / MODEL_FILE, info)
        trainer = _train_klr if kind == "klr" else partial(_train_network, kind)
        result, dataset = trainer(root, out, settings, progress)
        with atomic_path(out / SPLIT_FILE) as tmp:
            dataset.save_split(tmp)
        info.update(status="trained", result=result)
        _write_json(out / MODEL_FILE, info)
    return info


# --- evaluation --------------------------------------------------------------------------------

def _few(names: Sequence[str]) -> str:
    """A list of channel names, shortened for one line."""
    return f"{len(names)} ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''})"


def _names(runs: Sequence[tuple[Path, dict[str, Any]]]) -> list[str]:
    """Each model's name in the report: its folder's name (and preset); the whole path where two
    folders share a name, so that no model's results replace another's.

    Raises:
        ModelError: One folder is given twice.
    """
    folders = [folder.resolve() for folder, _ in runs]
    if len(set(folders)) < len(folders):
        raise ModelError(f"{next(f for f in folders if folders.count(f) > 1)}: given twice as --model")
    bases = [folder.name for folder, _ in runs]
    names = [str(folder) if bases.count(folder.name) > 1 else folder.name for folder, _ in runs]
    return [f"{name} ({preset})" if (preset := info["settings"].get("preset")) else name
            for name, (_, info) in zip(names, runs)]


def _loss_figure(runs: Sequence[tuple[str, dict[str, Any]]]) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        axes = figure.add_subplot()
        for name, info in runs:
            losses = info["result"]["losses"]
            axes.plot(range(1, len(losses) + 1), losses, marker=".", label=name)
        axes.set(xlabel="epoch", ylabel="training cross-entropy", title="Training loss")
        axes.legend()
    return draw


def _evaluate_networks(kind: str, root: Path, folders: Sequence[Path], progress: bool) -> Report:
    runs = [(folder, _read_model(folder, kind)) for folder in folders]
    rows: list[list[Any]] = []
    metrics: dict[str, Any] = {}
    report = Report(f"{kind} evaluation on {root}", {"kind": kind, "dataset": str(root.resolve()), "models": metrics})
    for name, (folder, info) in zip(_names(runs), runs):
        settings = Settings(**info["settings"])
        model = _load_network(kind, folder, info)
        dataset = NETWORKS[kind].data(root, "test", settings, progress, split_file=folder / SPLIT_FILE)
        if not len(dataset):
            raise ValueError(f"{root}: none of its episodes is in the test split of {folder}")
        trained_on = info["result"].get("channels")
        if trained_on is not None and dataset.channels != trained_on:
            raise ValueError(f"{root}: its sequences have the channels {_few(dataset.channels)}, {folder} was "
                             f"trained on {_few(trained_on)}")
        config = TrainConfig(batch_size=info["result"]["optimiser"]["batch_size"])
        if kind == "ndconv":
            results = robustness(model, dataset, config, progress=progress)
        else:
            labels, stable = predict(model, dataset, key=NETWORKS[kind].key, config=config, progress=progress)
            results = {"clean": classification_metrics(labels, stable > 0.5)}
        metrics[name] = {"model": str(folder), "settings": info["settings"], "split": settings.split_by,
                         "test_episodes": len(dataset), "parameters": info["result"]["parameters"],
                         "conditions": results}
        rows.append([name, settings.split_by, len(dataset), *(r["accuracy"] for r in results.values())])
        header = list(results)
    report.section("Accuracy on the test split",
                   "Test episodes are those of each model's saved split"
                   + (" (unseen objects for `object` splits)." if kind != "klr" else "."),
                   markdown_table(["model", "split", "test episodes", *header], rows))
    if kind == "ndconv":
        report.section("Robustness", "Contrast `255·(I/255)^α` and Gaussian noise of σ ∈ [0, β·255] applied to "
                       "every test frame (Zhao et al., Tables I–II); the noise is seeded per item.")
        report.figure("robustness.png", "accuracy under contrast and noise", _robustness_figure(metrics))
    f1_rows = [[name, m["conditions"]["clean"]["f1"], m["conditions"]["clean"]["confusion"]]
               for name, m in metrics.items()]
    report.section("F1 (stable) and confusion", "Confusion: [[unstable→unstable, unstable→stable], "
                   "[stable→unstable, stable→stable]] on the clean test split.",
                   markdown_table(["model", "F1", "confusion"], f1_rows))
    report.figure("training_loss.png", "training loss", _loss_figure(list(zip(_names(runs), (i for _, i in runs)))))
    return report


def _robustness_figure(metrics: dict[str, Any]) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        contrast, noise = figure.subplots(1, 2, sharey=True)
        for name, m in metrics.items():
            conditions = m["conditions"]
            alphas = [1.0] + [float(c.split("=")[1]) for c in conditions if c.startswith("alpha")]
            betas = [0.0] + [float(c.split("=")[1]) for c in conditions if c.startswith("beta")]
            clean = conditions["clean"]["accuracy"]
            contrast.plot(alphas, [clean] + [conditions[f"alpha={a}"]["accuracy"] for a in alphas[1:]], "o-",
                          label=name)
            noise.plot(betas, [clean] + [conditions[f"beta={b}"]["accuracy"] for b in betas[1:]], "o-", label=name)
        contrast.set(xlabel="contrast α (1 = clean)", ylabel="test accuracy", ylim=(0, 1.02))
        contrast.invert_xaxis()
        noise.set(xlabel="noise β (0 = clean)")
        noise.legend(fontsize="small")
    return draw


def _evaluate_klr(root: Path, folders: Sequence[Path], progress: bool) -> Report:
    if len(folders) != 1:
        raise ValueError("klr evaluates one model folder at a time")
    folder = folders[0]
    info = _read_model(folder, "klr")
    result = info["result"]
    model = _load_klr(folder, info)
    train_set = MomentFeatureDataset(root, "train", split_file=folder / SPLIT_FILE, progress=progress)
    test_set = MomentFeatureDataset(root, "test", split_file=folder / SPLIT_FILE, progress=progress)
    X, y, groups = train_set.to_numpy()
    Xt, yt, _ = test_set.to_numpy()
    if not len(yt):
        raise ValueError(f"{root}: none of its episodes is in the test split of {folder}")
    prototypes = test_set.prototypes
    predicted = {"per-prototype": model.predict(Xt, prototypes), "shapeless": model.shapeless_.predict(Xt)}
    overall = {name: classification_metrics(yt, p) for name, p in predicted.items()}
    per_prototype = {int(p): {name: classification_metrics(yt[prototypes == p], pred[prototypes == p])
                              for name, pred in predicted.items()} for p in np.unique(prototypes)}
    _, object_index = np.unique(groups, return_inverse=True)
    elimination = backward_elimination(X, y, object_index % ELIMINATION_FOLDS, result["c"], result["sigma"],
                                       test=(Xt, yt),
                                       feature_names=train_set.feature_names)
    metrics = {"kind": "klr", "dataset": str(root.resolve()), "model": str(folder), "c": result["c"],
               "sigma": result["sigma"], "test_episodes": len(yt), "overall": overall,
               "per_prototype": per_prototype,
               "elimination": {"removed": list(elimination.names), "dims": elimination.dims.tolist(),
                               "cv_accuracy": elimination.accuracy.tolist(),
                               "test_accuracy": np.asarray(elimination.test_accuracy).tolist()}}
    report = Report(f"klr evaluation on {root}", metrics)
    report.section("Model", f"Kernel logistic regression (Hyttinen et al.), c = {result['c']:.4g}, σ = "
                   f"{result['sigma']:.4g} (chosen by leave-one-object-out cross-validation on the training "
                   f"split: {result['cv_accuracy']:.1%}), {len(result['features'])} features, {len(y)} training "
                   f"and {len(yt)} test grasps.")
    rows = [["all", overall["per-prototype"]["n"], overall["per-prototype"]["accuracy"],
             overall["shapeless"]["accuracy"], overall["per-prototype"]["f1"], overall["shapeless"]["f1"]]]
    rows += [[f"prototype {p}", m["per-prototype"]["n"], m["per-prototype"]["accuracy"], m["shapeless"]["accuracy"],
              m["per-prototype"]["f1"], m["shapeless"]["f1"]] for p, m in per_prototype.items()]
    report.section("Per-prototype models against the shapeless model (test split)",
                   markdown_table(["grasps", "n", "accuracy per prototype", "accuracy shapeless", "F1 per prototype",
                                   "F1 shapeless"], rows))
    report.section("Backward feature elimination (Fig. 6)",
                   "At each step the feature whose removal lowers the accuracy on the training split least "
                   f"({ELIMINATION_FOLDS}-fold cross-validation over objects) is removed (ties: the lower mean "
                   "log-loss); test accuracy is that of the model refitted on the features kept. Removed first to "
                   "last: "
                   + ", ".join(f"`{name}`" for name in elimination.names) + ".")
    report.figure("elimination.png", "accuracy against the number of features", _elimination_figure(elimination))
    report.section("MDS of the grasp features (Fig. 7)")
    report.figure("mds.png", "MDS projection of the test grasps", _mds_figure(Xt, yt, prototypes))
    return report


def _elimination_figure(elimination: Any) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        axes = figure.add_subplot()
        axes.plot(elimination.dims, elimination.accuracy, "o-", label="cross-validated over objects (train)")
        if elimination.test_accuracy is not None:
            axes.plot(elimination.dims, elimination.test_accuracy, "s--", label="test split")
        axes.set(xlabel="feature dimensions kept", ylabel="accuracy", ylim=(0, 1.02),
                 title="Backward feature elimination")
        axes.invert_xaxis()
        axes.legend()
    return draw


def _mds_figure(X: np.ndarray, y: np.ndarray, prototypes: np.ndarray) -> Callable[[Any], None]:
    def draw(figure: Any) -> None:
        kinds = np.unique(prototypes)
        axes = np.atleast_1d(figure.subplots(1, len(kinds), squeeze=False)[0])
        for ax, p in zip(axes, kinds):
            chosen = prototypes == p
            points = mds(X[chosen]) if chosen.sum() > 2 else np.zeros((int(chosen.sum()), 2))
            for label, colour, text in ((1, "tab:green", "stable"), (0, "tab:red", "unstable")):
                at = y[chosen] == label
                ax.scatter(points[at, 0], points[at, 1], s=12, c=colour, label=text)
            ax.set(title=f"prototype {p}", xticks=[], yticks=[])
        axes[0].legend(fontsize="small")
    return draw


def evaluate_models(kind: str, root: str | Path, folders: Sequence[str | Path], out: str | Path, *,
                    progress: bool = True) -> list[Path]:
    """Evaluates trained models on the test split of their saved split and writes ``metrics.json``,
    ``report.md`` and PNG plots into ``out``; for ndconv the alpha / beta sweep of every model,
    side by side in one table. Returns the files written.

    Raises:
        ModelError: A folder is not a finished model of this kind.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown model {kind!r} (models: {', '.join(KINDS)})")
    root, out = Path(root), Path(out)
    report = (_evaluate_klr(root, [Path(f) for f in folders], progress) if kind == "klr"
              else _evaluate_networks(kind, root, [Path(f) for f in folders], progress))
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        return report.write(out)

