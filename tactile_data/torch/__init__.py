"""PyTorch datasets over a converted Parquet dataset (CONTRACT §5): frame triplets for the NDConv
network, moment features for kernel logistic regression, taxel sequences for Guo et al.'s network;
their transforms and splits.

    from tactile_data.torch import TripletDataset
    loader = torch.utils.data.DataLoader(TripletDataset("out", split="train"), batch_size=32, num_workers=2)
"""

from tactile_data.torch.base import EpisodeDataset
from tactile_data.torch.cache import CacheError
from tactile_data.torch.moments import MomentFeatureDataset, pad_moments
from tactile_data.torch.sequences import TaxelSequenceDataset, resize_time
from tactile_data.torch.splits import SplitSpec, assign_splits, load_split, save_split
from tactile_data.torch.transforms import Compose, Contrast, GaussianNoise, Normalize, Transform
from tactile_data.torch.triplets import TripletDataset, triplet_step

__all__ = [
    "CacheError",
    "Compose",
    "Contrast",
    "EpisodeDataset",
    "GaussianNoise",
    "MomentFeatureDataset",
    "Normalize",
    "SplitSpec",
    "TaxelSequenceDataset",
    "Transform",
    "TripletDataset",
    "assign_splits",
    "load_split",
    "pad_moments",
    "resize_time",
    "save_split",
    "triplet_step",
]
