"""TMR-style retrieval model: 186-D motion features, model, training, export, evaluation.

Importing this package does not import Lightning; the training modules
(``data``, ``module``, ``fit``) do.
"""

from semoco_motion.retrieval.features import FEATURE_DIM, FEATURE_FPS, FEATURE_SLICES, joints_to_features
from semoco_motion.retrieval.model import RetrievalConfig, RetrievalModel, file_model_id
from semoco_motion.retrieval.roles import evaluator_record, load_evaluator, load_teacher

__all__ = [
    "FEATURE_DIM",
    "FEATURE_FPS",
    "FEATURE_SLICES",
    "RetrievalConfig",
    "RetrievalModel",
    "evaluator_record",
    "file_model_id",
    "joints_to_features",
    "load_evaluator",
    "load_teacher",
]


def add_retrieval_commands(subparsers) -> None:
    """Register the ``retrieval`` subcommands on an argparse subparsers object (see :mod:`.cli`)."""
    from semoco_motion.retrieval.cli import add_retrieval_commands as _add

    _add(subparsers)
