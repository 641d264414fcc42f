"""Skill diffusion models: noise schedule, DiT-style score network, DSM training, checkpoints.

Public API::

    load_learned_factor(path, *, expected_node_dims=None) -> LearnedFactor   # a TemporalModel
    train_model(data, signature, *, config=TrainConfig(), out=None, ...) -> TrainResult
    load_signature(FACTOR.yaml) -> FactorSignature;  load_dataset(DATA.npz, signature) -> (M, dim)
    sample_model(model, n, *, steps=50, seed=0) -> (n, dim)   # one model on its own
"""

from gfc.diffusion.checkpoint import checkpoint_paths, read_checkpoint, write_checkpoint
from gfc.diffusion.factor import LearnedFactor, load_learned_factor
from gfc.diffusion.network import NETWORK_CONFIGS, NodeSpec, ScoreNet, build_network
from gfc.diffusion.sampling import sample_model
from gfc.diffusion.schedule import DEFAULT_SCHEDULE, NoiseSchedule
from gfc.diffusion.signature import (
    FactorSignature,
    dataset_matrix,
    load_dataset,
    load_signature,
    parse_signature,
)
from gfc.diffusion.train import TrainConfig, TrainResult, train_model

__all__ = [
    "DEFAULT_SCHEDULE",
    "NETWORK_CONFIGS",
    "FactorSignature",
    "LearnedFactor",
    "NodeSpec",
    "NoiseSchedule",
    "ScoreNet",
    "TrainConfig",
    "TrainResult",
    "build_network",
    "checkpoint_paths",
    "dataset_matrix",
    "load_dataset",
    "load_learned_factor",
    "load_signature",
    "parse_signature",
    "read_checkpoint",
    "sample_model",
    "train_model",
    "write_checkpoint",
]
